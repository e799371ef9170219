"""Registration of pbrlab's environments with Gymnasium, without importing gymnasium on ``import pbrlab``.

Gymnasium 1.x has no plugin entry points (its ``make`` imports only the module named in the
``"module:env-id"`` form), so a package registers its ids when it is imported. ``import pbrlab``
calls :func:`register_when_imported`: if gymnasium is already imported the ids are registered at
once, else a one-shot import hook registers them right after gymnasium's own import finishes. So
``import gymnasium, pbrlab`` and ``import pbrlab, gymnasium`` both give ``gymnasium.make("pbrlab/PBR-v0")``,
and a process that never imports gymnasium never loads it. ``gymnasium.make("pbrlab:pbrlab/PBR-v0")``
works without importing pbrlab first.

It imports nothing of pbrlab and the environment modules only when an environment is made, so it
sits at the bottom of the layers.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType
from typing import Any

ENV_ID = "pbrlab/PBR-v0"
"""Gymnasium id of :class:`~pbrlab.interop.gym.PBREnv` (vector entry point: PBRVectorEnv)."""
LED_ENV_ID = "pbrlab/PBR-LED-v0"
"""Gymnasium id of the env with an LED, a two-dimensional action (:func:`pbrlab.interop.gym.led_env`; vector entry
point :func:`pbrlab.interop.gym_vector.led_vector_env`)."""


def register_envs() -> bool:
    """Register ``pbrlab/PBR-v0`` and ``pbrlab/PBR-LED-v0`` with Gymnasium if it is installed; True if they are.

    ``gymnasium.make("pbrlab/PBR-v0", reward="productivity")`` then builds a
    :class:`~pbrlab.interop.gym.PBREnv`, and ``gymnasium.make_vec("pbrlab/PBR-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` a :class:`~pbrlab.interop.gym_vector.PBRVectorEnv`.
    The environment modules are imported only when an environment is made. Calling it again does
    nothing. It imports gymnasium; :func:`register_when_imported` does not.
    """
    if importlib.util.find_spec("gymnasium") is None:  # not installed (or blocked: None in sys.modules)
        return False
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="pbrlab.interop.gym:PBREnv",
                           vector_entry_point="pbrlab.interop.gym_vector:PBRVectorEnv")
    if LED_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=LED_ENV_ID, entry_point="pbrlab.interop.gym:led_env",
                           vector_entry_point="pbrlab.interop.gym_vector:led_vector_env")
    return True


class _Registering:
    """The loader of gymnasium, wrapped: its module is executed, then pbrlab's ids are registered."""

    def __init__(self, loader: Any) -> None:
        self.loader = loader

    def create_module(self, spec: Any) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        try:
            self.loader.exec_module(module)
        finally:  # the module keeps its own loader, as if nothing had come between
            module.__loader__ = self.loader
            if module.__spec__ is not None:
                module.__spec__.loader = self.loader
        register_envs()

    def __getattr__(self, name: str) -> Any:
        if name == "loader":
            raise AttributeError(name)
        return getattr(self.loader, name)


class _WhenImported:
    """A one-shot finder on ``sys.meta_path``: it answers for gymnasium only, with the registering loader."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        _unhook()
        spec = importlib.util.find_spec(fullname)  # the other finders'
        if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _Registering(spec.loader)  # type: ignore[assignment]  # a Loader by its methods
        return spec


_HOOK = _WhenImported()


def _unhook() -> None:
    while _HOOK in sys.meta_path:
        sys.meta_path.remove(_HOOK)


def register_when_imported() -> bool:
    """Register ``pbrlab/PBR-v0`` now if gymnasium is imported, else as soon as it is; never imports it.

    Returns True if the id is registered now, False if the registration waits for gymnasium's import.
    """
    if sys.modules.get("gymnasium") is not None:
        _unhook()
        return register_envs()
    if _HOOK not in sys.meta_path:
        sys.meta_path.insert(0, _HOOK)
    return False


__all__ = ["ENV_ID", "LED_ENV_ID", "register_envs", "register_when_imported"]
