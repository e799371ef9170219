"""pbrlab in neighbouring ecosystems: Gymnasium environments and python-control systems.

* :mod:`pbrlab.interop.gym`: :class:`~pbrlab.interop.gym.PBREnv` (one reactor), the adapters
  :class:`~pbrlab.interop.gym.ControllerPolicy` and :class:`~pbrlab.interop.gym.PolicyController`;
* :mod:`pbrlab.interop.gym_vector`: :class:`~pbrlab.interop.gym_vector.PBRVectorEnv` (N reactors
  stepped at once in compiled code);
* :mod:`pbrlab.interop.lti`: the plant and the simplified model as ``control.nlsys``, their
  linearization, and the linearized sampled-data loops with their margins.

Its ``__init__`` imports neither gymnasium nor python-control eagerly; ``import pbrlab`` registers the
environments through :mod:`pbrlab.registration` (:func:`register_envs`).
"""

from __future__ import annotations

from ..registration import ENV_ID, LED_ENV_ID, register_envs

__all__ = ["ENV_ID", "LED_ENV_ID", "register_envs"]
