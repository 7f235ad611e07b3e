"""Fast access to an acados solver's iterate, parameters and cost data.

``AcadosOcpSolver.set/get`` re-declare ctypes signatures and query dimensions on every
call (~10 us each; ~100 calls per step cost more than the solve itself). :class:`FastIO`
binds the few C entry points the hot path needs once, and, where the memory layout is
the expected one (checked at start-up against the C API), reads and writes the
per-stage BLASFEO vectors through NumPy views. Otherwise it falls back to the C API.
"""

from __future__ import annotations

import ctypes
from ctypes import c_char_p, c_int, c_void_p
from typing import Any

import numpy as np

from cf_overtake.mpc.acados_ocp import N_PARAMS

__all__ = ["FastIO", "row_addresses"]

_DVEC_BYTES = 32
"""sizeof(struct blasfeo_dvec) on 64-bit Linux."""


class FastIO:
    """Direct ctypes access to the solver's in/out structures.

    ``AcadosOcpSolver.set/get`` re-declare ctypes signatures and query dimensions on
    every call (~10 us each; ~100 calls per step cost more than the solve itself), so
    the few C entry points the hot path needs are bound once here, and they read and
    write preallocated NumPy buffers through precomputed row addresses.
    """

    def __init__(self, solver: Any, N: int, nx: int, nu: int) -> None:
        lib = solver.shared_lib
        self._cfg, self._dims = solver.nlp_config, solver.nlp_dims
        self._in, self._out, self._capsule = solver.nlp_in, solver.nlp_out, solver.capsule
        args6 = [c_void_p, c_void_p, c_void_p, c_int, c_char_p, c_void_p]
        self._out_set = lib.ocp_nlp_out_set
        self._out_get = lib.ocp_nlp_out_get
        self._cost_set = lib.ocp_nlp_cost_model_set
        self._con_set = lib.ocp_nlp_constraints_model_set
        for fn in (self._out_set, self._out_get, self._cost_set, self._con_set):
            fn.argtypes = args6
        self._params = getattr(lib, f"{solver.model_name}_acados_update_params")
        self._params.argtypes = [c_void_p, c_int, c_void_p, c_int]
        self._params.restype = c_int
        self.N = N
        # Buffers: initial guesses and parameters in, solution out, x0 for the bounds.
        self.x_in = np.zeros((N + 1, nx))
        self.u_in = np.zeros((N, nu))
        self.p_in = np.zeros((N + 1, N_PARAMS))
        self.x_out = np.zeros((N + 1, nx))
        self.u_out = np.zeros((N, nu))
        self.x0 = np.zeros(nx)
        self._rows = {name: row_addresses(getattr(self, name)) for name in
                      ("x_in", "u_in", "p_in", "x_out", "u_out")}  # fmt: skip
        self._x0_addr = c_void_p(self.x0.ctypes.data)
        self.nx, self.nu = nx, nu
        self._views = self._map_iterate()

    def push(self) -> None:
        """Send x_in, u_in, p_in and x0 (as the stage-0 bounds) to the solver."""
        cfg, dims, out, N = self._cfg, self._dims, self._out, self.N
        pr = self._rows["p_in"]
        if self._views is not None:
            for k, view in enumerate(self._views):
                if k < N:
                    view[: self.nu] = self.u_in[k]
                    view[self.nu : self.nu + self.nx] = self.x_in[k]
                else:
                    view[: self.nx] = self.x_in[k]
        else:
            xr, ur = self._rows["x_in"], self._rows["u_in"]
            for k in range(N):
                self._out_set(cfg, dims, out, k, b"x", xr[k])
                self._out_set(cfg, dims, out, k, b"u", ur[k])
            self._out_set(cfg, dims, out, N, b"x", xr[N])
        for k in range(N + 1):
            if self._params(self._capsule, k, pr[k], N_PARAMS) != 0:
                raise RuntimeError(f"acados rejected the parameters of stage {k}")
        self._con_set(cfg, dims, self._in, 0, b"lbx", self._x0_addr)
        self._con_set(cfg, dims, self._in, 0, b"ubx", self._x0_addr)

    def pull(self) -> None:
        """Copy the solver's x and u into x_out, u_out."""
        if self._views is not None:
            N, nu, nx = self.N, self.nu, self.nx
            for k, view in enumerate(self._views):
                if k < N:
                    self.u_out[k] = view[:nu]
                    self.x_out[k] = view[nu : nu + nx]
                else:
                    self.x_out[k] = view[:nx]
            return
        cfg, dims, out, N = self._cfg, self._dims, self._out, self.N
        xr, ur = self._rows["x_out"], self._rows["u_out"]
        for k in range(N):
            self._out_get(cfg, dims, out, k, b"x", xr[k])
            self._out_get(cfg, dims, out, k, b"u", ur[k])
        self._out_get(cfg, dims, out, N, b"x", xr[N])

    def _map_iterate(self) -> list[np.ndarray] | None:
        """NumPy views on the solver's per-stage [u; x; slacks] vectors, if the memory
        layout is the one we expect (checked against ocp_nlp_out_get/set); else None.

        ``ocp_nlp_out`` starts with ``struct blasfeo_dvec *ux``; a ``blasfeo_dvec`` is
        ``{double *mem; double *pa; int m; int pm; int memsize;}`` (32 bytes). Writing
        the initial guess through views saves ~100 ctypes calls (~0.2 ms) per solve.
        """
        try:
            ux = ctypes.cast(self._out, ctypes.POINTER(ctypes.c_void_p))[0]
            views = []
            for k in range(self.N + 1):
                dvec = ux + k * _DVEC_BYTES
                pa = ctypes.cast(dvec + 8, ctypes.POINTER(ctypes.c_void_p))[0]
                m = ctypes.cast(dvec + 16, ctypes.POINTER(ctypes.c_int))[0]
                n = (self.nu if k < self.N else 0) + self.nx
                if pa is None or m < n:
                    return None
                buf = (ctypes.c_double * m).from_address(pa)
                views.append(np.frombuffer(buf, dtype=np.float64))
            # Check: what the C API writes, the views read, and the reverse.
            probe_x = np.arange(1.0, self.nx + 1.0)
            probe_u = -np.arange(1.0, self.nu + 1.0)
            cfg, dims, out = self._cfg, self._dims, self._out
            for k in (0, self.N // 2, self.N):
                self._out_set(cfg, dims, out, k, b"x", c_void_p(probe_x.ctypes.data))
                nu = self.nu if k < self.N else 0
                if not np.array_equal(views[k][nu : nu + self.nx], probe_x):
                    return None
                if k < self.N:
                    self._out_set(cfg, dims, out, k, b"u", c_void_p(probe_u.ctypes.data))
                    if not np.array_equal(views[k][: self.nu], probe_u):
                        return None
            back = np.zeros(self.nx)
            views[1][self.nu : self.nu + self.nx] = probe_x[::-1]
            self._out_get(cfg, dims, out, 1, b"x", c_void_p(back.ctypes.data))
            return views if np.array_equal(back, probe_x[::-1]) else None
        except (ValueError, TypeError, OSError):  # pragma: no cover - defensive
            return None

    def set_cost(self, stage: int, field: bytes, value: np.ndarray) -> None:
        """Cost data (e.g. b"yref") of a stage (value float64, contiguous)."""
        self._cost_set(self._cfg, self._dims, self._in, stage, field, c_void_p(value.ctypes.data))


def row_addresses(buffer: np.ndarray) -> list[c_void_p]:
    """Addresses of the rows of a C-contiguous float64 array."""
    base, stride = buffer.ctypes.data, buffer.strides[0]
    return [c_void_p(base + k * stride) for k in range(buffer.shape[0])]
