"""``--list-components`` and ``--list-tuners``: every component and tuner found, where it
comes from, what it offers, and (for a tuner) whether it can run for the chosen component."""

from __future__ import annotations


def tuner_lines(component: str | None = None, backend: str | None = None) -> list[str]:
    """One line per tuner: name, summary, where it comes from; a tuner that cannot run for
    ``component`` (None: the default) on ``backend`` is marked ✗ with the reason, one that
    runs on numerical gradients says so; a broken plugin is listed with its error."""
    from lattune_core.components import DEFAULT_COMPONENT, get_component
    from lattune_core.tuners.registry import entries, fit

    spec = get_component(component or DEFAULT_COMPONENT)
    which = f"{spec.name} ({backend or spec.default_backend})"
    lines = [f"tuners for {which}:"]
    for found in entries():
        source = (
            "" if found.distribution in ("lattune-tui", "lattune-core")
            else "  (registered at run time)" if found.distribution == "-"
            else f"  ({found.distribution} {found.version})"
        )  # fmt: skip
        if found.spec is None:
            lines.append(f"✗ {found.name:6} cannot load: {found.error}{source}")
            continue
        can = fit(found.spec, spec, backend)
        mark = "✗" if can.reason else " "
        why = f"  [cannot run: {can.reason}]" if can.reason else (
            f"  [{can.note}]" if can.note else ""
        )  # fmt: skip
        lines.append(f"{mark} {found.name:6} {found.spec.summary}{source}{why}")
    return lines


def component_lines() -> list[str]:
    """One block per component: name, distribution and version, then its summary, backends,
    parameter and vehicle files and what its default backend can do; a broken plugin with
    its error."""
    from lattune_core.components import entries

    lines: list[str] = []
    for found in entries():
        lines.append(f"{found.name}  ({found.distribution} {found.version})")
        spec = found.component
        if spec is None:
            lines.append(f"    cannot load: {found.error}")
            continue
        lines.append(f"    {spec.summary}")
        backends = ", ".join(
            f"{name}{' (default)' if name == spec.default_backend else ''}"
            for name in spec.backends
        )
        lines.append(f"    backends: {backends}")
        try:
            fmt = spec.file_format()
            if fmt is not None:
                lines.append(f"    parameter file: {fmt.description}")
            vehicle = spec.vehicle_format()
            if vehicle is not None:
                lines.append(f"    vehicle file: {vehicle.description}, --vehicle FILE")
            caps = spec.capabilities()
        except Exception as exc:  # a file format or backend that does not import: said, not fatal
            lines.append(f"    cannot load all of it here: {type(exc).__name__}: {exc}")
            continue
        offered = [
            ("exact sensitivities" if caps.sensitivities else "finite differences"),
            *(["one-step (ukf)"] if caps.one_step else []),
            *(["speed schedules"] if caps.schedules else []),
        ]
        lines.append(f"    {len(spec.weight_names)} parameters; {', '.join(offered)}")
    return lines
