"""Compiled batched physics of the CfOvertake-v0 ego drone (C99 + pthreads).

* :class:`~cf_overtake.envs.native.physics.NativePhysics`: N drones with per-world
  parameter arrays, the report's 13-state in and out;
* :class:`~cf_overtake.envs.native.batch.NativeBatch`: the same physics over the MuJoCo
  scene's state rows, in place of ``mujoco.batch.Batch`` in the batched env
  (``physics="native"``);
* :mod:`~cf_overtake.envs.native.build`: the C (``cf_native.c``) built at first use into
  the project's cache, loaded with ctypes.

tests/test_native_physics.py pins it to the MuJoCo scene.
"""

from __future__ import annotations

from cf_overtake.envs.native.batch import NativeBatch, PhysicsBackend
from cf_overtake.envs.native.build import NativeBuildError
from cf_overtake.envs.native.physics import Integrator, NativePhysics

__all__ = ["Integrator", "NativeBatch", "NativeBuildError", "NativePhysics", "PhysicsBackend"]
