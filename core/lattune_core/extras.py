"""Which extra brings a missing optional module, said as the pip command that installs it.

An import error names a module, and a module is not its package's name (protobuf installs
``google.protobuf``), nor is the extra that brings it written anywhere the user sees.
The distribution that ships lattune's code is asked instead: its requirements under an
extra name the package, and PEP 610's ``direct_url.json`` says whether it was installed
from a folder (the README's ``pip install -e .``), where pip must be pointed again; a
name on an index would fetch some other project.
"""

from __future__ import annotations

import json
import re
from importlib.metadata import Distribution, distributions, packages_distributions
from urllib.parse import unquote, urlparse

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_EXTRA = re.compile(r"extra\s*==\s*['\"]([^'\"]+)['\"]")


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _where(found: list[Distribution]) -> tuple[str, str, bool]:
    """What pip installs a distribution from again: the name or folder the extra follows,
    what comes after it (a VCS URL, PEP 508's ``name[extra] @ url``), and whether it was
    editable. ``found`` are its metadata as seen on the path (a source tree's ``.egg-info``
    beside the installed ``.dist-info``, which alone records where it came from)."""
    name = str(found[0].metadata["Name"])
    for dist in found:
        text = dist.read_text("direct_url.json")
        if not text:
            continue
        try:
            url = json.loads(text)
        except ValueError:
            continue
        parsed = urlparse(str(url.get("url", "")))
        if parsed.scheme == "file":
            return unquote(parsed.path), "", bool(url.get("dir_info", {}).get("editable"))
        if "vcs_info" in url:  # pip install git+URL
            return name, f" @ {url['url']}", False
    return name, "", False


def install_hint(module: str, missing: str) -> str | None:
    """``pip install '…[EXTRA]'`` where the distribution that ships ``module`` (a dotted
    name of lattune's or a plugin's) declares the package of ``missing`` (the module the
    import error names) under an extra; None where none does.

    Where no requirement is named like a part of the module (protobuf's namespace
    ``google`` missing as a whole), the extra named like a part of ``module`` is the one:
    ``…components.apollo_lqr.param_file`` needs the ``apollo`` extra.
    """
    parts = {_normal(part) for part in missing.split(".")}
    path = module.partition(":")[0]
    named = {_normal(part) for part in re.split(r"[._]", path)}
    for name in dict.fromkeys(packages_distributions().get(path.partition(".")[0], [])):
        found = list(distributions(name=name))
        extras: dict[str, bool] = {}
        for line in (found[0].requires if found else None) or []:
            package, extra = _NAME.match(line), _EXTRA.search(line)
            if package and extra:
                extras[extra.group(1)] = extras.get(extra.group(1), False) or (
                    _normal(package.group()) in parts
                )
        chosen = [e for e, brings in extras.items() if brings] or [
            e for e in extras if _normal(e) in named
        ]
        if chosen:
            where, after, editable = _where(found)
            flag = "-e " if editable else ""
            return f"pip install {flag}'{where}[{chosen[0]}]{after}'"
    return None
