"""Rules of the registry found by an outside review: a clashing CLI flag, defaults of a law taken out."""

from __future__ import annotations

import dataclasses

import pytest

from pbrlab import config, registry
from pbrlab.control.law import Tuning

from . import toy_law


def test_a_law_whose_flag_is_another_tunings_flag_is_refused():
    # before: accepted, and every `pbrlab` command (--help included) then died in argparse
    clash = dataclasses.replace(toy_law.LAW, name="toy-clash",
                                params=(Tuning("kc2", 2.0, "m^3 kg^-1 h^-1", "positive", "--Kp", "gain"),
                                        *toy_law.LAW.params[1:]))
    with pytest.raises(ValueError, match="flag '--Kp'"):
        registry.register(clash)
    assert "toy-clash" not in registry.KINDS


@pytest.mark.parametrize("flag", ["kc", "-k", "--", "--a b", 3])
def test_a_tuning_flag_must_look_like_a_long_option(flag):
    with pytest.raises(ValueError, match="Tuning.flag"):
        Tuning("kc", 2.0, "h^-1", "positive", flag, "gain")


def test_unregister_forgets_the_laws_defaults_and_register_brings_them_back():
    law = toy_law.LAW
    registry.register(law)
    try:
        keys = {f"{law.name}.{t.name}" for t in law.params}
        assert keys <= set(config.defaults)
    finally:
        registry.unregister(law.name)
    assert not keys & set(config.defaults)  # before: left behind, so a redefinition with another default failed
    registry.register(law)
    try:
        assert keys <= set(config.defaults)
    finally:
        registry.unregister(law.name)


@pytest.mark.parametrize("options,shown", [
    ({"fastmath": True, "error_model": "numpy"}, "fastmath=True"),
    ({}, "error_model='python'"),  # numba's default: a step that raises where the inlined copy gives inf/nan
])
def test_a_step_compiled_with_other_arithmetic_than_the_engine_is_refused(options, shown):
    # the engine inlines each law's step into its loop under pbrlab's JIT options (loop.dispatch_source), where the
    # step's own fastmath / error_model do not hold: such a law could differ from its own step(), so it is refused
    import numba as nb

    step = nb.njit(**options)(toy_law.toy_step.py_func)
    other = dataclasses.replace(toy_law.LAW, name="toy-fast", step=step)
    with pytest.raises(ValueError, match=f"step of 'toy-fast' is compiled with .*{shown}") as exc:
        registry.register(other)
    assert "\n" not in str(exc.value)
    assert "toy-fast" not in registry.KINDS
    same = nb.njit(**toy_law.JIT_OPTIONS)(toy_law.toy_step.py_func)  # the engine's options: accepted
    registry.register(dataclasses.replace(toy_law.LAW, name="toy-same", step=same))
    registry.unregister("toy-same")
