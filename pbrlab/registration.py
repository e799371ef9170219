"""Registration of pbrlab's environments with Gymnasium, done by ``import pbrlab`` (gymnasium 1.x has no plugin
entry points). It imports nothing of pbrlab and the environment modules only when an environment is made, so it
sits at the bottom of the layers.
"""

from __future__ import annotations

import importlib.util

ENV_ID = "pbrlab/PBR-v0"
"""Gymnasium id of :class:`~pbrlab.interop.gym.PBREnv` (vector entry point: PBRVectorEnv)."""


def register_envs() -> bool:
    """Register ``pbrlab/PBR-v0`` with Gymnasium if it is installed; True if it is registered.

    ``gymnasium.make("pbrlab/PBR-v0", reward="productivity")`` then builds a
    :class:`~pbrlab.interop.gym.PBREnv`, and ``gymnasium.make_vec("pbrlab/PBR-v0", num_envs=N,
    vectorization_mode="vector_entry_point")`` a :class:`~pbrlab.interop.gym_vector.PBRVectorEnv`.
    The environment modules are imported only when an environment is made. Calling it again does
    nothing.
    """
    if importlib.util.find_spec("gymnasium") is None:
        return False
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="pbrlab.interop.gym:PBREnv",
                           vector_entry_point="pbrlab.interop.gym_vector:PBRVectorEnv")
    return True



__all__ = ["ENV_ID", "register_envs"]
