"""Advance a batch of cloths to static equilibrium, with a stated convergence test and instability
detection.

Integrator (Eq. 7, M q'' + K q' + S q = F): symplectic (semi-implicit) Euler with the mass-proportional
damping term taken implicitly, v' = (v + dt F(x)/m) / (1 + c dt), x' = x + dt v', followed by the pedestal
contact (projection, inelastic normal, Coulomb friction). Stable for dt below 2/omega_max; the builder picks
dt at 90 % of a bound on that limit for each cloth.

Convergence test, evaluated every ``check_every`` steps for every cloth: the largest node displacement over
the window divided by the window's duration (a window-averaged speed) is below ``speed_tol`` (m/s) at two
consecutive checks. (The instantaneous speed carries float32 round-off jitter of about omega_max times
the position ulp, ~1e-4 m/s, which the window average removes.) With damping c, a residual force F on a node of mass m drives
it at about F/(m c), so this bounds the residual to m c speed_tol (exactly: the net force averaged over
the window is m (dv + c dx) / T for a free node, and dv is negligible in the tail), i.e. 0.24 % of a node's
weight at the default 2 mm/s and c = 12 1/s. The instantaneous ``residual`` reported (the largest
|net force| / (m g) including the contact reaction) is float32-limited: round-off alone leaves about 1e-2.
A converged cloth is frozen while the others run on.

Tail damping (``tail_damping``, default "auto"): once a cloth's window speed falls steadily but slowly (an
overdamped creep of a fold: decay rate r < 0.4 c), its damping is halved for the rest of the solve. An
overdamped mode of frequency w decays at about w^2 / c, so less damping reaches the same rest shape sooner;
the equilibrium of the damped static problem does not depend on c (measured: the 36 study drapes' rest
shapes agree with and without it to 0.01 DC points). The convergence bound above then tightens with c.
A drape is multistable (seeds end in different node counts), so a different path could end in another
mode; measured with the cell + angle and the springs + chord models (c = 1.2 / 2 / 3 cm x 12 seeds, 6 mm,
benchmarks/tail_damping_multistable.py): "auto" against off ended in the same node count on all 72 pairs,
DC within 0.019 points; 35 of the 72 switched (the other 37: the same DC and steps). Not a guarantee: a
fixed switch to 6 1/s once came before a late snap-through and changed that drape's rest shape
(docs/simulator.md, "Tail damping"); "auto" judges each falling run by its decay rate and leaves ring-downs alone.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import threading
import time

import numpy as np

from sim import kernels as K
from sim.bands import BandBarrier, BandPace, gathered_elements, node_bands, run_in_threads
from sim.model import Model
from sim.state import State

BLOWUP_SPEED = 30.0  # m/s: a falling 30 cm drape never exceeds ~2 m/s
BLOWUP_STRAIN = 0.5  # springs stretched by 50 % mean the explicit step has diverged
# The step kernel solve uses unless told: "reference" (kernels.step_kernel) until the fast kernel's GPU speed-up
# is measured (benchmarks/gpu/kernel_compare.py); both give the same result (tests/test_sim_kernels_fast.py).
DEFAULT_KERNEL = "reference"
# Convergence defaults (docs/simulator.md, "Steps to equilibrium"): stop when the window-averaged speed is below
# 2 mm/s at two consecutive checks, i.e. the persisting net force on every node is below c * 2 mm/s / g =
# 0.24 % of its weight at the shipped damping c = 12 1/s (0.12 % once the tail damping has halved c).
# Measured on 36 drapes (c = 1.2 / 2 / 3 cm x 12 seeds, 6 mm): DC within 0.059 points of the drape run on to
# 0.1 mm/s, -18 / -26 / -27 % steps against the earlier 1 mm/s without tail damping.
DEFAULT_SPEED_TOL = 2e-3  # m/s
DEFAULT_TAIL_DAMPING = "auto"  # halve the damping of an overdamped creeping tail (see solve)
# The lowered support plate (ClothParams.support_speed, opt-in): a check at which some overhang node lies less than
# this above the plate counts as "the plate holds the cloth", and the cloth may not converge (it moves with the
# plate, slowly enough to pass the speed test) nor switch its tail damping. A node resting on the plate lies on it
# (0); the plate goes down vs * check_every * dt between checks (0.5-1.5 mm at 0.03 m/s and 200 steps).
SUPPORT_TOUCH = 1e-3  # m


class InstabilityError(RuntimeError):
    """A cloth diverged; the message names the likely cause."""


class SolveCancelled(RuntimeError):
    """``solve``'s callback asked it to stop (returned False, or raised this itself). No result is returned,
    so a partial drape cannot be mistaken for an equilibrium; the model is left reusable (every solve starts
    from its own ``init``). ``steps``: the steps done when it stopped."""

    def __init__(self, steps: int = 0, message: str = "the solve was cancelled by its callback"):
        super().__init__(f"{message} after {steps} steps")
        self.steps = steps


@dataclasses.dataclass
class SolveProgress:
    """What ``solve(callback=...)`` is handed at every convergence check (one object per check).

    The statistics are small (B,) arrays; the positions stay on the device until :meth:`positions` is
    called, so a callback that only watches the speed, or that shows a cloth a few times per second,
    costs the solver nothing in between."""

    model: Model
    steps: int  # steps done so far (a frozen cloth stopped counting: see ``converged``)
    speed: np.ndarray  # (B,) window-averaged max node speed over the last window (m/s; 0 once frozen)
    residual: np.ndarray  # (B,) max |net force| / (m g) at this check
    converged: np.ndarray  # (B,) bool: converged (and frozen) by this check
    failed: np.ndarray  # (B,) bool: diverged (and frozen) by this check
    state: State = dataclasses.field(repr=False)  # the solver's current state (read it, do not write it)
    # where sim.batch.solve_drapes spread the caller's batch over threads (else None): (B,) these cloths' indices in
    # it, and its size
    cloth_ids: np.ndarray | None = None
    batch_cloths: int | None = None

    def positions(self, cloth: int | None = None) -> np.ndarray:
        """A copy of the current node positions, (B, ncell, 3) float64, or (ncell, 3) of one ``cloth``."""
        ncell = self.model.grid.ncell
        if cloth is None:
            return self.state.positions().reshape(self.model.n_cloths, ncell, 3)
        # a slice of the Warp array: on a GPU only that cloth crosses to the host
        if self.state.soa:  # (3, N) rows, one per component
            return np.ascontiguousarray(self.state.x[:, cloth * ncell:(cloth + 1) * ncell].numpy().T, dtype=np.float64)
        part = self.state.x[cloth * ncell:(cloth + 1) * ncell].numpy().astype(np.float64)
        return np.ascontiguousarray(part[:, :3]) if self.state.wide else part


@dataclasses.dataclass
class SolveResult:
    positions: np.ndarray  # (B, ncell, 3) float64
    steps: np.ndarray  # (B,) steps taken by each cloth
    converged: np.ndarray  # (B,) bool
    failure: list  # (B,) None or a message naming the cause
    speed: np.ndarray  # (B,) max node speed at the last check (m/s)
    residual: np.ndarray  # (B,) max |net force| / (m g) at the last check
    strain: np.ndarray  # (B,) max stretch-spring strain at the last check
    seconds: float  # wall time of the stepping (excludes compile)
    cpu_seconds: float  # CPU time of the solving thread during the stepping (on a shared machine: the load-free cost)
    compile_seconds: float  # Warp module compile (or kernel-cache load) time
    sim_time: np.ndarray  # (B,) simulated seconds
    damping: np.ndarray | None = None  # (B,) damping (1/s) each cloth ended with (differs where tail_damping switched it)
    # (B,) simulated seconds of the last check at which the lowered support plate held the cloth (NaN: no plate)
    support_release_s: np.ndarray | None = None
    # node_threads > 1: the fraction of the steps that ran banded (the rest ran serially, where that was faster)
    banded_fraction: float | None = None


_COMPILED: set = set()


def quiet_warp() -> None:
    """Silence Warp's start-up banner and module-load lines: they go to stdout, which may carry JSON."""
    import warp as wp

    if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
        wp.config.log_level = wp.LOG_WARNING  # Warp >= 1.19
    else:
        wp.config.quiet = True
    _init_without_cuda_notice(wp)


# printed by Warp's C library straight to file descriptor 2 by every start on a machine without an NVIDIA driver
_NO_CUDA_NOTICE = b"Could not find or load the NVIDIA CUDA driver"
_WARP_START_LOCK = threading.Lock()
_WARP_STARTED = False


def _init_without_cuda_notice(wp) -> None:
    """``wp.init()`` with Warp's no-CUDA-driver line dropped from stderr (the rest passes through).

    The line came with every command on a CPU machine, so a bad input's ``error: ...`` was two lines, not the
    one line of DESIGN §5, and a ``--device cpu`` run does not need it; ``--device cuda`` without a GPU still
    says so in its own error. Done once per process, under a lock: fd 2 is process-wide, and two threads (the
    GUI's jobs) swapping it in turn could leave it pointing at a deleted temporary file.
    """
    global _WARP_STARTED
    with _WARP_START_LOCK:
        if not _WARP_STARTED:
            _init_with_stderr_filtered(wp)
            _WARP_STARTED = True


def _init_with_stderr_filtered(wp) -> None:
    """``wp.init()`` with fd 2 caught in a temporary file, then passed on without the no-CUDA line."""
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        kept = [line for line in captured.read().splitlines(keepends=True) if _NO_CUDA_NOTICE not in line]
    if kept:
        sys.stderr.write(b"".join(kept).decode(errors="replace"))
        sys.stderr.flush()


def load_kernels(device: str) -> float:
    """Compile (or load from Warp's kernel cache) the kernel module for ``device``; seconds spent."""
    import warp as wp

    if device in _COMPILED:
        return 0.0
    quiet_warp()
    t0 = time.perf_counter()
    wp.load_module(K, device=device)
    _COMPILED.add(device)
    return time.perf_counter() - t0


def _instability_message(model: Model, b: int, steps: int, why: str) -> str:
    from sim.builder import DT_SAFETY, stable_dt

    p = model.params[b]
    h = model.grid.h
    dt = float(model.prm[b, K.P_DT])
    limit = stable_dt(p, h, float(model.prm[b, K.P_MASS])) / DT_SAFETY
    head = f"drape {b} diverged after {steps} steps ({why})"
    if dt > limit:
        return (f"{head}: time step {dt:.3g} s is too large for stretch stiffness {p.stretch_stiffness:g} N/m, "
                f"shear {p.shear_stiffness * p.shear_ratio:g} N/m and bending {p.bending_rigidity:.3g} N·m at "
                f"spacing {h * 1e3:g} mm and density {p.areal_density:g} kg/m²: the stability limit is "
                f"{limit:.3g} s; use a smaller --dt (or leave it automatic)")
    if p.softening > 0:
        return f"{head}: the nonlinear bending (softening {p.softening:g}) made the step unstable; lower it"
    return (f"{head} although the time step {dt:.3g} s is within the stability limit {limit:.3g} s: "
            f"check the contact parameters (friction {p.friction:g}, edge radius {p.edge_radius:g} m)")


def angle_element_nodes(model: Model) -> np.ndarray:
    """(B, ncell) bool: the sample nodes whose elements in kernels.angle_terms_kernel (the x and y triplets centred
    on the node, the cell whose lower-left corner it is, its springs to (i+1, j) and (i, j+1)) contain a node that
    moves, i.e. node (i, j) where one of (i, j), (i -/+ 1, j), (i, j -/+ 1), (i+1, j+1) moves. Only these elements'
    forces are read (held and rig-clamped nodes take no step), so the pass skips the inside of the held disc (and the
    chord-form cloths of a mixed batch)."""
    g = model.grid
    mv = model.moving_nodes() & (model.prm[:, K.P_BANGLE] > 0.5)[:, None]  # a chord cloth of a batch needs none
    mv = mv.reshape(model.n_cloths, g.ny, g.nx)
    need = mv.copy()
    need[:, :, 1:] |= mv[:, :, :-1]
    need[:, :, :-1] |= mv[:, :, 1:]
    need[:, 1:, :] |= mv[:, :-1, :]
    need[:, :-1, :] |= mv[:, 1:, :]
    need[:, :-1, :-1] |= mv[:, 1:, 1:]
    return need.reshape(model.n_cloths, g.ncell) & g.active[None, :]


def solve(model: Model, init: np.ndarray, max_steps: int = 20000, check_every: int = 50,
          speed_tol: float = DEFAULT_SPEED_TOL, progress: bool = False, raise_on_failure: bool = True,
          history: list | None = None, use_graph: bool | None = None, callback=None, kernel: str | None = None,
          block_dim: int | None = None, skip_held: bool = True, soa: bool | None = None,
          wide: bool = False, tail_damping: float | str | None = DEFAULT_TAIL_DAMPING, tail_checks: int = 5,
          tail_speed: float = 2e-2, node_threads: int = 1) -> SolveResult:
    """Run every cloth of ``model`` from positions ``init`` ((B*ncell, 3), at rest) to static equilibrium.

    ``history``, if given, receives (steps, max speed per cloth, max residual per cloth) at every check.
    ``callback``, if given, is called at every convergence check with a :class:`SolveProgress` (after that
    check's convergence and instability tests); returning ``False`` stops the solve, which then raises
    :class:`SolveCancelled` (any other return value goes on; an exception the callback raises propagates
    unchanged). It runs on the solver's thread, so it should be quick (throttle anything heavy).
    ``use_graph``: replay each block of steps as a captured Warp graph (default: on CUDA only).
    ``kernel``: "fast" (kernels.step_kernel_fast: threads only for moving nodes of unconverged cloths,
    structure-of-arrays state on CUDA) or "reference" (kernels.step_kernel, one thread per grid cell); same
    physics. None: DEFAULT_KERNEL.
    ``block_dim``: threads per CUDA block (Warp's default 256). ``skip_held=False`` gives the fast kernel
    threads for the held nodes too, ``soa`` picks the fast kernel's state layout (default: structure-of-arrays
    on CUDA, vec3 on the CPU); both only for the benchmark's attribution of the speed-up. ``wide=True`` gives
    the fast kernel vec4 state arrays instead (one 16-byte load per neighbour on CUDA; overrides ``soa``).
    ``tail_damping`` (1/s, None: off; default DEFAULT_TAIL_DAMPING): a cloth whose window speed has fallen at ``tail_checks`` consecutive
    checks and is below ``tail_speed`` (m/s) switches to this damping for the rest of its solve (the
    equilibrium of the damped static problem does not depend on the damping; the path to it does).
    ``"critical"``: the damping that damps the creeping mode critically, 2 sqrt(r (c - r)) for a window
    speed decaying at the rate r (1/s) under damping c (an overdamped mode of frequency w decays at
    r = c/2 - sqrt(c^2/4 - w^2)), kept within [c/4, c]; ``"auto"``: c/2 for such a tail. With either, a run
    that decays at r >= 0.4 c (ringing down, not an overdamped creep) keeps c, and the next falling run is
    judged afresh; a cloth switches at most once.
    ``node_threads`` (CPU only): step the nodes on that many threads, each a band of the moving nodes, one barrier
    per step (:func:`node_bands`). Every node's arithmetic is unchanged, so the result is bit-identical to one thread
    (the step uses the fast kernel, bit-identical to the reference kernel on the CPU); it is for a solve of fewer
    cloths than idle cores (a single drape). Not with the lowered support plate, which advances once per step."""
    import warp as wp

    if tail_damping is not None and tail_damping not in ("auto", "critical") and not (
            isinstance(tail_damping, (int, float)) and math.isfinite(tail_damping) and tail_damping >= 0):
        raise ValueError(f"tail_damping must be None, 'auto', 'critical' or a damping >= 0 in 1/s, got {tail_damping!r}")
    # the opt-in large-angle bend form: one more pass per step (kernels.angle_terms_kernel, then the step's gather)
    angle_bending = bool(np.any(model.prm[:, K.P_BANGLE] > 0.5))
    if kernel is None:
        kernel = DEFAULT_KERNEL
    if kernel not in ("fast", "reference"):
        raise ValueError(f"kernel must be 'fast' or 'reference', got {kernel!r}")
    device = model.device
    node_threads = int(node_threads)
    if node_threads < 1:
        raise ValueError(f"node_threads must be at least 1, got {node_threads}")
    if node_threads > 1 and wp.get_device(device).is_cuda:
        raise ValueError("node_threads is for the CPU (a CUDA launch already spreads the nodes over the GPU)")
    if np.any(model.prm[:, K.P_SUPV] > 0.0):
        node_threads = 1  # the lowered support plate's height advances once per step, before every node's step
    fast = kernel == "fast" or node_threads > 1
    compile_s = load_kernels(device)
    if soa is None:
        soa = wp.get_device(device).is_cuda
    if model.mask_wp is None:
        model.upload()
    B, g = model.n_cloths, model.grid
    check_every = max(2, int(check_every) // 2 * 2)  # even: the ping-pong buffers end where they started
    a = State.from_numpy(init, device, soa=fast and soa and not wide, wide=fast and wide)
    # the fast kernel skips held nodes (and converged cloths): both buffers must agree there from the start
    b_state = a.copy() if fast else State.like(a)
    stats = wp.zeros((B, K.NSTAT), dtype=wp.float32, device=device)
    snap = wp.clone(a.x)
    prm = model.prm.copy()
    prm[:, K.P_FROZEN] = 0.0
    model.prm_wp.assign(prm)
    dim = B * g.ncell
    if fast:
        listed = model.moving_nodes() if skip_held else np.broadcast_to(g.active, (B, g.ncell))
    if angle_bending:
        element_nodes = angle_element_nodes(model)
    launch_opts = {} if block_dim is None else {"block_dim": int(block_dim)}
    launches = {}
    window = None
    # the angle form's element forces (bending, axial springs, cell shear), computed by their own pass before each step
    angle_terms = {}
    terms = wp.zeros((K.ANGLE_TERMS, dim if angle_bending else 1), dtype=wp.vec3, device=device)

    # node_threads: the moving nodes cut into bands, one per thread, each with its own element terms (its nodes and the
    # halo its gather reads) and its own statistics (the kernels' atomic maxima are not atomic across CPU threads),
    # merged after each chunk. A chunk runs either banded or serially (the serial launches below), whichever the
    # last timings say is faster (the other core may be busy); both give the same bits.
    bands = node_threads
    band_terms = [terms] + [wp.zeros_like(terms) for _ in range(bands - 1)]
    band_stats = [stats] + [wp.zeros_like(stats) for _ in range(bands - 1)]
    band_launches = [dict() for _ in range(bands)]
    band_angle = [dict() for _ in range(bands)]

    def pack(step_nodes, terms_nodes, terms_arr, stats_arr, angle_out: dict, step_out: dict):
        """Record the element pass over ``terms_nodes`` and the step over ``step_nodes`` (the fast kernel; None: the
        reference kernel over the grid) for both buffer directions and record flags."""
        as_wp = lambda idx: wp.array(idx.astype(np.int32), dtype=wp.int32, device=device)  # noqa: E731
        step_wp = as_wp(step_nodes) if step_nodes is not None else None
        terms_wp = as_wp(terms_nodes) if terms_nodes is not None else None
        for direction, (src, dst) in enumerate(((a, b_state), (b_state, a))):
            if terms_nodes is not None:
                angle_out[direction] = wp.launch(
                    K.angle_terms_kernel, dim=len(terms_nodes), device=device, record_cmd=True, **launch_opts,
                    inputs=[terms_wp, src.x, model.mask_wp, model.prm_wp,
                            model.clamp_soa_wp if a.soa else model.clamp_wp, g.nx, g.ncell, terms_arr])
            for record in (0, 1):
                if step_nodes is not None:
                    step_out[direction, record] = wp.launch(
                        K.step_kernel_fast, dim=len(step_nodes), device=device, record_cmd=True, **launch_opts,
                        inputs=[step_wp, src.x, src.v, dst.x, dst.v, model.mask_wp, model.prm_wp,
                                model.clamp_soa_wp if a.soa else model.clamp_wp,
                                g.nx, g.ncell, record, stats_arr, terms_arr])
                else:
                    step_out[direction, record] = wp.launch(
                        K.step_kernel, dim=dim, device=device, record_cmd=True, **launch_opts,
                        inputs=[src.x, src.v, dst.x, dst.v, model.mask_wp, model.prm_wp, model.clamp_wp, g.nx, g.ny,
                                g.ncell, float(g.icx), float(g.icy), record, stats_arr, terms_arr])

    def pack_launches():
        """Pre-packed launches (Warp's record_cmd): the CPU path is bound by per-launch Python overhead at
        small batches, so the argument packing is done once, for both buffer directions and record flags.
        The fast kernel's node list holds the moving nodes of the cloths that still run (the angle form's element
        pass, for either kernel, the nodes of angle_element_nodes of those cloths); with node_threads, also cut into
        bands."""
        nonlocal window
        running = (prm[:, K.P_FROZEN] < 0.5)[:, None]
        node_list = np.flatnonzero(listed & running) if fast else None
        element_list = np.flatnonzero(element_nodes & running) if angle_bending else None
        if fast:
            window = (K.window_kernel_fast, len(node_list),
                      [wp.array(node_list.astype(np.int32), dtype=wp.int32, device=device), a.x, snap, g.ncell, stats])
        else:
            window = (K.window_kernel, dim, [a.x, snap, model.mask_wp, g.ncell, stats])
        pack(node_list, element_list, terms, stats, angle_terms, launches)
        if bands > 1:
            for t, band in enumerate(node_bands(node_list, bands)):
                pack(band, gathered_elements(band, element_list, g.nx, dim) if angle_bending else None,
                     band_terms[t], band_stats[t], band_angle[t], band_launches[t])

    pack_launches()

    # the lowered support plate (opt-in): one more launch per step, only where some cloth has one
    support = bool(np.any(prm[:, K.P_SUPV] > 0.0))
    if support:
        support_advance = wp.launch(K.support_advance_kernel, dim=B, device=device, record_cmd=True,
                                    inputs=[model.prm_wp])
        support_drop = 0.5 * np.array([q.sample_diameter - q.pedestal_diameter for q in model.params])  # R_s - R_p
        support_release = np.where(prm[:, K.P_SUPV] > 0.0, 0.0, np.nan)
        moving_nodes = model.moving_nodes()

    barrier = BandBarrier(bands) if bands > 1 else None
    band_cpu = [0.0]  # the band threads' CPU time (the main thread's is thread_time's)
    pace = BandPace() if bands > 1 else None

    def band_steps(t: int, n: int) -> float:
        """n steps of band t; each step ends at the barrier, since the next one reads every band's new positions.
        Returns the thread's CPU seconds."""
        c = time.thread_time()
        angle, step = band_angle[t], band_launches[t]
        try:
            for s in range(n):
                if angle_bending:
                    angle[s % 2].launch()
                step[s % 2, int(s == n - 1)].launch()
                barrier.wait(t)
        except BaseException:
            barrier.abort(t)  # release the other bands rather than leave them waiting
            raise
        return time.thread_time() - c

    def chunk(n: int):
        banded = pace is not None and pace.next_banded()
        start = time.perf_counter()
        if banded:
            band_cpu[0] += sum(run_in_threads([lambda t=t: band_steps(t, n) for t in range(bands)])[1:])
        else:
            for s in range(n):
                if support:
                    support_advance.launch()
                if angle_bending:
                    angle_terms[s % 2].launch()
                launches[s % 2, int(s == n - 1)].launch()
        if pace is not None:
            pace.record(banded, (time.perf_counter() - start) / n, n)

    graph = None
    if use_graph is None:
        use_graph = wp.get_device(device).is_cuda
    steps = np.zeros(B, dtype=np.int64)
    quiet = np.zeros(B, dtype=np.int64)
    falling = np.zeros(B, dtype=np.int64)  # consecutive checks with a falling window speed (tail damping)
    prev_speed = np.full(B, -np.inf)  # the first check starts a run
    run_start = np.zeros(B)  # window speed at the start of the current falling run (tail damping)
    tail_on = np.zeros(B, dtype=bool)
    converged = np.zeros(B, dtype=bool)
    failure: list = [None] * B
    last = np.zeros((B, K.NSTAT))
    t0 = time.perf_counter()
    c0 = time.thread_time()  # this thread's: sim.batch runs several solves at once
    done = 0
    next_report = t0 + 2.0
    while done < max_steps:
        n = check_every if max_steps - done >= check_every else max(2, (max_steps - done) // 2 * 2)
        if support:  # the plate's height at the chunk's start, from each cloth's own simulated time
            prm[:, K.P_SUPZ] = np.where(prm[:, K.P_SUPV] > 0.0, -prm[:, K.P_SUPV] * (steps * model.dt()), 0.0)
            model.prm_wp.assign(prm)
        for band_stat in band_stats:
            band_stat.zero_()
        if use_graph and n == check_every:
            if graph is None:
                with wp.ScopedCapture(device=device) as cap:
                    chunk(n)
                graph = cap.graph
            wp.capture_launch(graph)
        else:
            chunk(n)
        wp.launch(window[0], dim=window[1], device=device, inputs=window[2])
        done += n
        st = np.maximum.reduce([band_stat.numpy() for band_stat in band_stats])
        live = (prm[:, K.P_FROZEN] < 0.5)
        if history is not None:
            history.append((done, st[:, K.S_DISP] / (n * model.prm[:, K.P_DT]), st[:, K.S_RESID].copy()))
        steps[live] += n
        changed = False
        retuned = False
        held = np.zeros(B, dtype=bool)
        if support and np.any(prm[live, K.P_SUPV] > 0.0):
            held, plate_gone = support_contact(model, a, prm, steps, moving_nodes, support_drop)
            support_release[held] = (steps * model.dt())[held]
            if np.any(plate_gone & live):  # below anything the cloth can reach: the drop's physics from now on
                prm[plate_gone & live, K.P_SUPV] = 0.0
                retuned = True
        for b in np.flatnonzero(live):
            last[b] = st[b]
            why = None
            if st[b, K.S_BAD] > 0 or not np.all(np.isfinite(st[b])):
                why = "non-finite positions"
            elif st[b, K.S_SPEED] > BLOWUP_SPEED:
                why = f"energy blow-up: node speed {st[b, K.S_SPEED]:.3g} m/s"
            elif st[b, K.S_STRAIN] > BLOWUP_STRAIN:
                why = f"energy blow-up: spring strain {st[b, K.S_STRAIN]:.2f}"
            if why is not None:
                failure[b] = _instability_message(model, b, int(steps[b]), why)
                prm[b, K.P_FROZEN] = 1.0
                changed = True
                continue
            window_speed = st[b, K.S_DISP] / (n * model.prm[b, K.P_DT])
            last[b, K.S_SPEED] = window_speed
            quiet[b] = quiet[b] + 1 if window_speed < speed_tol else 0
            if held[b]:  # the support plate holds it: moving with the plate, not converging; no tail damping yet
                quiet[b] = 0
                falling[b], prev_speed[b] = 0, -np.inf
            elif tail_damping is not None and not tail_on[b]:
                if window_speed < prev_speed[b]:
                    falling[b] += 1
                else:
                    falling[b], run_start[b] = 0, window_speed
                prev_speed[b] = window_speed
                if falling[b] >= tail_checks and window_speed < tail_speed:
                    damp = float(prm[b, K.P_DAMP])
                    if tail_damping in ("critical", "auto"):
                        rate = math.log(run_start[b] / max(window_speed, 1e-30)) / (falling[b] * n * float(prm[b, K.P_DT]))
                        if rate >= 0.4 * damp:  # not an overdamped creep: less damping would only make it ring
                            new = damp
                        elif tail_damping == "auto":
                            new = 0.5 * damp
                        else:
                            new = min(max(2.0 * math.sqrt(rate * (damp - rate)), 0.25 * damp), damp)
                    else:
                        new = float(tail_damping)
                    if new != damp:
                        tail_on[b] = True
                        prm[b, K.P_DAMP] = new
                        retuned = True
                    else:  # a fast decay (ringing down, not creeping): watch the next falling run
                        falling[b], run_start[b] = 0, window_speed
            if quiet[b] >= 2:
                converged[b] = True
                prm[b, K.P_FROZEN] = 1.0
                changed = True
        if changed or retuned:
            model.prm_wp.assign(prm)
        if changed:
            if fast and not np.all(prm[:, K.P_FROZEN] > 0.5):  # drop the frozen cloths' nodes: re-pack, re-capture
                pack_launches()
                graph = None
        if callback is not None:
            seen = SolveProgress(model=model, steps=done, speed=st[:, K.S_DISP] / (n * model.prm[:, K.P_DT]),
                                 residual=st[:, K.S_RESID].copy(), converged=converged.copy(),
                                 failed=np.array([f is not None for f in failure]), state=a)
            if callback(seen) is False:
                raise SolveCancelled(done)
        if progress and time.perf_counter() > next_report:
            next_report = time.perf_counter() + 2.0
            sys.stderr.write(f"simulate: {done} steps, {int(converged.sum())}/{B} converged, "
                             f"max speed {last[:, K.S_SPEED].max():.2e} m/s\n")
        if np.all(prm[:, K.P_FROZEN] > 0.5):
            break
    positions = a.positions().reshape(B, g.ncell, 3)
    seconds = time.perf_counter() - t0
    cpu_seconds = time.thread_time() - c0 + band_cpu[0]
    if raise_on_failure:
        bad = [f for f in failure if f]
        if bad:
            raise InstabilityError(bad[0] + (f" (and {len(bad) - 1} more drapes)" if len(bad) > 1 else ""))
    return SolveResult(positions=positions, steps=steps, converged=converged, failure=failure,
                       speed=last[:, K.S_SPEED].copy(), residual=last[:, K.S_RESID].copy(),
                       strain=last[:, K.S_STRAIN].copy(), seconds=seconds, cpu_seconds=cpu_seconds,
                       compile_seconds=compile_s,
                       sim_time=steps * model.dt(), damping=prm[:, K.P_DAMP].astype(np.float64),
                       support_release_s=support_release if support else None,
                       banded_fraction=None if pace is None else pace.banded_steps / max(1, done))


def support_contact(model: Model, state: State, prm: np.ndarray, steps: np.ndarray, moving: np.ndarray,
                    drop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the lowered support plate stands after a chunk: (held, gone), (B,) bool each. ``held``: the plate is on
    and some moving overhang node (r > R_p) lies less than SUPPORT_TOUCH above it. ``gone``: the plate is below
    -(R_s - R_p) (``drop``), where no node of the sample can reach it, so the solver switches it off."""
    g = model.grid
    on = prm[:, K.P_SUPV] > 0.0
    zs = -prm[:, K.P_SUPV].astype(np.float64) * steps * model.dt()
    gone = on & (zs < -drop)
    x = state.positions().reshape(model.n_cloths, g.ncell, 3)
    held = np.zeros(model.n_cloths, dtype=bool)
    for b in np.flatnonzero(on & ~gone):
        p = x[b][moving[b]]
        outer = np.hypot(p[:, 0], p[:, 1]) > prm[b, K.P_RP]
        held[b] = bool(np.any(p[outer, 2] < zs[b] + SUPPORT_TOUCH))
    return held, gone
