"""An optional module's install hint names the extra that brings it, from where lattune was
installed: the README's editable install from this clone, so pip is pointed at it again
(a bare 'lattune[apollo]' fetched some other project's name from the index)."""

from __future__ import annotations

import pytest

from lattune_core.extras import install_hint

from conftest import ROOT


@pytest.mark.parametrize(
    ("module", "missing", "extra"),
    [
        ("lattune_core.components.apollo_lqr.files:FORMAT", "google.protobuf", "apollo"),
        # protobuf's namespace missing as a whole: the extra the component's module names
        ("lattune_core.components.apollo_lqr.param_file:FORMAT", "google", "apollo"),
        ("lattune_core.io.apollo.record", "cyber_record", "apollo"),
        ("lattune_core.evaluate.compute", "distributed.client", "dask"),
        ("lattune_core.components.autoware_mpc.port", "osqp", "autoware"),
    ],
)
def test_the_extra_that_brings_a_module_from_this_clone(module, missing, extra) -> None:
    assert install_hint(module, missing) == f"pip install -e '{ROOT}[{extra}]'"


def test_no_hint_for_a_package_no_extra_brings_or_code_no_distribution_ships() -> None:
    assert install_hint("lattune_core.io", "numpy") is None  # a requirement, no extra
    assert install_hint("lattune_core.io", "google") is None  # no package, no extra named
    assert install_hint("not_installed_anywhere.module", "google.protobuf") is None
