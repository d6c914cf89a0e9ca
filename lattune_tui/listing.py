"""``--list-components``: every component found, where it comes from, what it offers."""

from __future__ import annotations


def component_lines() -> list[str]:
    """One block per component: name, distribution and version, then its summary, backends,
    parameter file and what its default backend can do; a broken plugin with its error."""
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
        fmt = spec.file_format()
        if fmt is not None:
            lines.append(f"    parameter file: {fmt.description}")
        try:
            caps = spec.capabilities()
        except Exception as exc:  # a backend that does not import: said, not fatal
            lines.append(f"    its default backend cannot load: {type(exc).__name__}: {exc}")
            continue
        offered = [
            ("exact sensitivities" if caps.sensitivities else "finite differences"),
            *(["one-step (ukf)"] if caps.one_step else []),
            *(["speed schedules"] if caps.schedules else []),
        ]
        lines.append(f"    {len(spec.weight_names)} parameters; {', '.join(offered)}")
    return lines
