"""The real-time solver: acados SQP-RTI with partial-condensing HPIPM on the same OCP.

The model stays in CasADi (the very RK4 of :mod:`cf_overtake.dynamics`, given to acados
as a discrete dynamics expression). acados generates C code for the problem and
compiles it; that happens once per problem (config + parameters + this code), into a
cache folder (``$CF_OVERTAKE_CACHE`` or ``~/.cache/cf_overtake``), guarded by a file
lock so parallel workers build it only once.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import io
import json
import logging
import os
import time
from ctypes import c_char_p, c_int, c_void_p
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from cf_overtake.dynamics import POS
from cf_overtake.mpc.acados_env import AcadosUnavailableError, acados_install_dir, acados_template
from cf_overtake.mpc.problem import ProblemData
from cf_overtake.mpc.solution import BackendSolution

__all__ = ["AcadosRtiBackend", "cache_root"]

log = logging.getLogger(__name__)

_H_UPPER_M2 = 100.0
"""Upper bound of the squared obstacle distance (m^2): inactive (|p| <= 1.5 m keeps the
distance below ~5.2 m), but small, since a huge bound ruins HPIPM's conditioning
(measured: 1e9 made every QP hit its iteration cap)."""

_STAGE0_OFFSET_M = np.array([0.0, 0.0, 1.0])
"""Stage 0's obstacle parameter is the current position plus this: stage 0 is fixed by
(3) and carries no keep-out constraint (this acados applies path constraints there), so
its constraint is placed where it is satisfied and inactive (distance^2 = 1 m^2)."""

_DVEC_BYTES = 32
"""sizeof(struct blasfeo_dvec) on 64-bit Linux."""

N_PARAMS = 6
"""Per-stage parameters: obstacle position (3), acceleration disturbance (3)."""

_SOURCES = (
    "dynamics.py",
    "quaternion.py",
    "mpc/acados_backend.py",
    "mpc/problem.py",
    "mpc/attitude_model.py",
)


def cache_root() -> Path:
    """Folder for generated solvers: ``$CF_OVERTAKE_CACHE`` or ``~/.cache/cf_overtake``."""
    root = os.environ.get("CF_OVERTAKE_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "cf_overtake"


def _problem_key(problem: ProblemData) -> str:
    """Hash of everything the generated code depends on."""
    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    h.update(json.dumps(problem.config.to_dict(), sort_keys=True).encode())
    h.update(repr(problem.params).encode())
    h.update(str(acados_install_dir()).encode())
    for name in _SOURCES:
        h.update((pkg / name).read_bytes())
    return h.hexdigest()[:16]


def _build_ocp(problem: ProblemData, export_dir: Path) -> Any:
    """The AcadosOcp of the problem in :mod:`cf_overtake.mpc.problem`."""
    at = acados_template()
    cfg, N = problem.config, problem.N
    ocp = at.AcadosOcp()

    # ---- model: x = zeta, u = scaled rotor-speed deviation,
    #      p = (obstacle position (m), acceleration disturbance (world, m/s^2))
    NX, NU = problem.nx, problem.nu
    x = ca.SX.sym("x", NX)
    du = ca.SX.sym("du", NU)
    p = ca.SX.sym("p", N_PARAMS)
    obstacle, disturbance = p[:3], p[3:]
    model = at.AcadosModel()
    model.name = f"cf_overtake_{problem.model.value}"
    model.x, model.u, model.p = x, du, p
    model.disc_dyn_expr = problem.dynamics(x, du, disturbance)
    if cfg.obstacle_avoidance:
        dist2 = ca.sumsqr(x[POS] - obstacle)
        model.con_h_expr = dist2
        model.con_h_expr_e = dist2
    ocp.model = model
    ocp.parameter_values = np.r_[_STAGE0_OFFSET_M, np.zeros(3)]

    # ---- objective: linear least squares on (zeta - zeta_trg, du), terminal Q_N
    ny = NX + NU
    ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    ocp.cost.Vx = np.vstack([np.eye(NX), np.zeros((NU, NX))])
    ocp.cost.Vu = np.vstack([np.zeros((NX, NU)), np.eye(NU)])
    ocp.cost.W = np.block([[problem.Q, np.zeros((NX, NU))], [np.zeros((NU, NX)), problem.R]])
    ocp.cost.yref = np.zeros(ny)
    ocp.cost.Vx_e = np.eye(NX)
    ocp.cost.W_e = problem.Q_terminal
    ocp.cost.yref_e = np.zeros(NX)

    # ---- constraints: x0 (3), control bounds (7), hard positions and soft v/omega (6)
    con = ocp.constraints
    con.x0 = np.zeros(NX)
    con.idxbu = np.arange(NU)
    con.lbu, con.ubu = problem.du_min, problem.du_max
    idxbx = np.r_[np.arange(NX)[POS], problem.soft_idx]
    xmax = np.r_[np.full(3, problem.position_max), problem.soft_bound]
    n_soft = len(problem.soft_idx)
    for suffix in ("", "_e"):
        setattr(con, "idxbx" + suffix, idxbx)
        setattr(con, "lbx" + suffix, -xmax)
        setattr(con, "ubx" + suffix, xmax)
        setattr(con, "idxsbx" + suffix, np.arange(3, 3 + n_soft))
        for side in ("l", "u"):
            setattr(ocp.cost, f"z{side}{suffix}", np.full(n_soft, cfg.slack_l1))
            setattr(ocp.cost, f"Z{side}{suffix}", np.full(n_soft, cfg.slack_l2))
        if cfg.obstacle_avoidance:
            setattr(con, "lh" + suffix, np.array([problem.keepout_radius_m**2]))
            setattr(con, "uh" + suffix, np.array([_H_UPPER_M2]))

    # ---- solver: one SQP iteration per control step on a partially condensed QP
    opts = ocp.solver_options
    ocp.dims.N = N
    opts.tf = N * cfg.dt_s
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = "SQP_RTI"
    # Exact Hessian, projected to positive definite per stage. Measured: with the
    # Gauss-Newton Hessian the RTI falls into a period-2 cycle (rotor speeds alternating
    # by ~2000 RPM every step, yaw rate +-0.6 rad/s): the report's Q puts almost no weight
    # on attitude (1e-3) and rates (1e-5), where the dynamics' curvature times the large
    # multipliers of the position error is what GN drops. EXACT + PROJECT: 25 RPM/step,
    # closed-loop cost -3 %, for +0.25 ms per solve.
    opts.hessian_approx = "EXACT"
    opts.regularize_method = "PROJECT"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = max(1, N // 4)
    opts.qp_solver_iter_max = 100
    opts.qp_solver_warm_start = 1
    # Measured on the closed-loop cases (see scripts/benchmark.py): SPEED_ABS with a
    # 1e-5 QP tolerance halves the QP time of the default BALANCE mode, same plans.
    opts.hpipm_mode = "SPEED_ABS"
    opts.qp_tol = 1e-5
    opts.print_level = 0
    ocp.code_export_directory = str(export_dir / "c_generated_code")
    return ocp


class _FastIO:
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
        self._rows = {name: _row_addresses(getattr(self, name)) for name in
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


def _row_addresses(buffer: np.ndarray) -> list[c_void_p]:
    """Addresses of the rows of a C-contiguous float64 array."""
    base, stride = buffer.ctypes.data, buffer.strides[0]
    return [c_void_p(base + k * stride) for k in range(buffer.shape[0])]


class AcadosRtiBackend:
    """One real-time iteration per solve (``rti_warmup_iterations`` after a reset)."""

    def __init__(self, problem: ProblemData) -> None:
        self.problem = problem
        self._solver = self._load_or_build(problem)
        self._io = _FastIO(self._solver, problem.N, problem.nx, problem.nu)
        # acados multiplies each stage cost by its time step (0.02 s) but not the terminal
        # cost; undo that so the OCP is exactly the one IPOPT solves (measured: with the
        # scaling the terminal cost weighed 50x more and the first controls saturated).
        one = np.ones(1)
        for k in range(problem.N):
            self._io.set_cost(k, b"scaling", one)
        self._first = True
        self._yref_target: np.ndarray | None = None

    @staticmethod
    def _load_or_build(problem: ProblemData) -> Any:
        at = acados_template()
        folder = cache_root() / "acados" / _problem_key(problem)
        folder.mkdir(parents=True, exist_ok=True)
        json_file = folder / "acados_ocp.json"
        done = folder / "BUILT"
        with open(folder / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            cwd = os.getcwd()
            try:
                os.chdir(folder)  # acados writes a few files into the working directory
                built = done.is_file()
                if not built:
                    log.warning(
                        "Building the acados MPC solver (first use of this configuration, "
                        "~5-20 s) into %s",
                        folder,
                    )
                t0 = time.perf_counter()
                ocp = _build_ocp(problem, folder)
                captured = io.StringIO()
                try:
                    with contextlib.redirect_stdout(captured):
                        solver = at.AcadosOcpSolver(
                            ocp,
                            json_file=str(json_file),
                            generate=not built,
                            build=not built,
                            verbose=False,
                        )
                except Exception as e:  # acados raises bare Exceptions and OSErrors
                    done.unlink(missing_ok=True)
                    raise AcadosUnavailableError(
                        f"could not {'load' if built else 'generate and compile'} the acados "
                        f"MPC solver in {folder} ({type(e).__name__}: {e}). It needs gcc and "
                        "make on the PATH; delete that folder to rebuild, or use "
                        "solver='ipopt' (slower, no compilation)."
                    ) from e
                if not built:
                    done.write_text(f"{time.perf_counter() - t0:.1f} s\n")
            finally:
                os.chdir(cwd)
        return solver

    def reset(self) -> None:
        """The next solve starts cold: solver memory cleared, warm-up iterations.

        Measured (DAgger labelling): after a run of failed QPs every later solve of the
        same acados solver failed too, across episodes, until its memory was reset.
        """
        self._solver.reset()
        self._first = True

    def _set_target(self, x_trg: np.ndarray) -> None:
        """yref of every stage; only when the target changed."""
        if self._yref_target is not None and np.array_equal(self._yref_target, x_trg):
            return
        yref = np.ascontiguousarray(np.r_[x_trg, np.zeros(self.problem.nu)])
        yref_e = np.ascontiguousarray(x_trg, dtype=float)
        for k in range(self.problem.N):
            self._io.set_cost(k, b"yref", yref)
        self._io.set_cost(self.problem.N, b"yref", yref_e)
        self._yref_target = yref_e.copy()

    def solve(
        self,
        x0: np.ndarray,
        x_trg: np.ndarray,
        obstacle: np.ndarray,
        disturbance: np.ndarray,
        x_guess: np.ndarray,
        du_guess: np.ndarray,
    ) -> BackendSolution:
        """One RTI step (preparation + feedback) from the given initial guess."""
        io = self._io
        self._set_target(x_trg)
        io.x_in[:] = x_guess
        io.u_in[:] = du_guess
        io.p_in[:, :3] = obstacle
        io.p_in[0, :3] = x0[POS] + _STAGE0_OFFSET_M
        io.p_in[:, 3:] = disturbance
        io.x0[:] = x0
        io.push()
        n_iter = self.problem.config.rti_warmup_iterations if self._first else 1
        status = 0
        for _ in range(n_iter):
            status = self._solver.solve()
            if status not in (0, 2):
                break
        self._first = False
        io.pull()
        if status not in (0, 2):  # a failed QP leaves the solver's memory unusable
            self._solver.reset()
            self._first = True
        X, U = io.x_out.copy(), io.u_out.copy()
        ok = status in (0, 2) and bool(np.all(np.isfinite(X)) and np.all(np.isfinite(U)))
        return BackendSolution(
            success=ok, states=X, du=U, iterations=n_iter, message=f"acados status {status}"
        )
