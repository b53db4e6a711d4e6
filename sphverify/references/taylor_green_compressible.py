"""Weakly-compressible Taylor-Green: the flow a weakly-compressible solver actually approximates.

The solver discretises, in Lagrangian form,

    d rho / dt = -rho div u,    du/dt = -grad p / rho + (mu / rho) lap u,    p = p(rho) (the EOS),

started from the incompressible Taylor-Green fields with ``rho`` from the inverse EOS of the
exact pressure (``TaylorGreen.setup``). At a finite Mach number this flow is not the
incompressible vortex: the initial ``div u = 0`` is not that of the slow compressible flow
(``div u = -(1 / rho c^2) Dp/Dt`` there, and ``u . grad p`` of the vortex is not zero), so
acoustic waves of velocity amplitude ``O(Ma^2 U)`` are excited, and the vortical mode itself is
changed at ``O(Ma^2)``. No resolution removes that part. The velocity error of a run therefore
splits exactly as

    u_sph - u_exact = (u_sph - u_wc) + (u_wc - u_exact)
                      discretisation   compressibility (the model's own error)

where ``u_wc`` is the solution of the equations above. This module computes ``u_wc`` in the
Eulerian form

    d rho / dt = -div(rho u),   du/dt = -(u . grad) u - p'(rho) grad rho / rho + (mu / rho) lap u

on the periodic unit square by Fourier collocation (N x N points, the 2/3 rule on the
products' inputs) and the classical RK4 at an acoustic CFL of 0.5. The solution is smooth
(its spectrum falls geometrically), so a modest N is exact to round-off; ``Solution`` checks
that its highest retained modes are below ``TAIL_TOLERANCE`` of the largest and raises
otherwise. At Ma 0.1, Re 100, t = 1 the compressibility part is an L1 error of 1.0e-3
(2.5e-4 at Ma 0.05, 6.2e-5 at Ma 0.025: Ma^2 to 1 %), tested in tests/test_compressible_reference.py.

Viscous form: ``mu lap u / rho`` (the corrected Laplacian and Morris' operator); the
Monaghan-Gingold term approximates ``(mu / rho)(lap u + 2 grad div u)`` in 2-D, which differs
only where ``div u = O(Ma^2)`` is not zero (a correction of order ``Ma^2 / Re`` that this
reference does not model).
"""
from __future__ import annotations

import hashlib
import math
import os
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit

#: Largest |coefficient| of the outermost retained shell (max(|i|, |j|) = the last wavenumber
#: index below the 2/3 cut), relative to the largest, at which the reference counts as
#: resolved. The spectrum falls geometrically, about 4.5x per shell at Ma 0.1, Re 100, t = 1
#: (shell 10: 4.6e-9, shell 15: 1.1e-12, measured with 48 modes), so the truncation error of
#: the velocity is of this order relative to U, far below any error a particle run reaches.
TAIL_TOLERANCE = 1e-8
#: Collocation points per direction tried first, and the most ``reference_velocity`` escalates to.
MODES = 48
MAX_MODES = 192
#: Acoustic CFL of the reference's RK4, dt = CFL dx / (c0 + 1.5 U). Its time error dominates
#: the reference's: at Ma 0.1, Re 100, t = 1, 48 modes, CFL 0.5 is 2.0e-7 of U off the
#: 96-mode, CFL 0.25 solution (the same 2.0e-7 as the dt/2 difference at 48 modes: the modes
#: are not the limit); 0.25 brings it to about 1e-8 (RK4: 16x per halving).
CFL = 0.25
#: The march is stored as the velocity coefficients at every ``NODE_EVERY``-th base step (the
#: "nodes"); the velocity at any time is the degree-``STENCIL - 1`` Lagrange interpolant of the
#: ``STENCIL`` nearest nodes. Its error is below 2e-11 of U at Ma 0.1, Re 100 (measured against a
#: direct march to the same times, tests/test_compressible_reference.py; estimate for the
#: O(Ma^2 U) acoustic mode of frequency c0 4 pi sampled every 8 steps: 875 (w H)^10 / 10! Ma^2 U
#: ~ 1e-9 U), far below the reference's own time error (about 1e-8 of U, ``CFL``). Because every
#: request interpolates the same stored nodes, the result at a time does not depend on what was
#: asked before, in this process or another (a resumed run scores exactly as a straight one).
NODE_EVERY = 4
STENCIL = 10
#: Nodes per cache file: a file is one immutable chunk of the march (written once, atomically,
#: with a checksum), so later runs extend the march by whole chunks and never rewrite a file.
CHUNK_NODES = 64


@dataclass(frozen=True)
class WeaklyCompressibleTaylorGreen:
    """The weakly-compressible Taylor-Green flow at ``re``, ``mach`` and ``eos`` ("linear" or
    "tait"), unit square, ``U = rho0 = L = 1``; ``modes`` collocation points per direction."""

    re: float
    mach: float
    eos: str = "linear"
    modes: int = MODES

    def __post_init__(self):
        if not (math.isfinite(self.re) and self.re > 0):
            raise ValueError(f"re: must be > 0 and finite, got {self.re!r}")
        if not (math.isfinite(self.mach) and 0 < self.mach <= 0.3):
            raise ValueError(f"mach: must be in (0, 0.3], got {self.mach!r}")
        if self.eos not in ("linear", "tait"):
            raise ValueError(f"eos: must be 'linear' or 'tait', got {self.eos!r}")
        if not (isinstance(self.modes, int) and 8 <= self.modes <= 512 and self.modes % 2 == 0):
            raise ValueError(f"modes: must be an even integer in [8, 512], got {self.modes!r}")


def base_step(re: float, mach: float, modes: int = MODES) -> float:
    """The reference's RK4 step: the acoustic limit ``CFL dx / (c0 + 1.5 U)`` or the viscous
    one ``1 / (nu k_max^2)`` at the 2/3 cut, whichever is smaller."""
    kmax = 2.0 * np.pi * math.sqrt(2.0) * (math.ceil(modes / 3.0) - 1)
    return min(CFL * (1.0 / modes) / (1.0 / mach + 1.5), re / (kmax * kmax))


class Unresolved(ValueError):
    """The reference's outermost retained modes are above ``TAIL_TOLERANCE``."""


# --------------------------------------------------------------------------------------------
# The disk cache: one folder per flow, one file per chunk of nodes

#: Format of the chunk files (part of the folder name: a new format never reads an old file).
CACHE_FORMAT = 2
_warned: set = set()


def _march_source() -> bytes:
    """The source of everything the stored nodes depend on: the right-hand side, the RK4 step,
    the initial state and grid, the march of a chunk and the step size (an edit of how nodes
    are evaluated or stored elsewhere in this module does not invalidate the caches)."""
    import inspect

    parts = [Solution.__init__, Solution._forward, Solution._backward, Solution._rhs, Solution._rk4,
             Solution._march_chunk, Solution._check_resolved, _sound_speed_squared, _initial_density, base_step]
    try:
        return "".join(inspect.getsource(f) for f in parts).encode()
    except (OSError, TypeError):  # no source (a frozen install): the module's bytes instead
        try:
            return Path(__file__).read_bytes()
        except OSError:
            return b""


def _flow_key(flow: WeaklyCompressibleTaylorGreen) -> str:
    """Hash of everything the stored nodes depend on: the flow, the marching constants and the
    source of the march (``_march_source``), so an edit of the equations starts afresh."""
    desc = repr((CACHE_FORMAT, flow, CFL, NODE_EVERY, CHUNK_NODES, TAIL_TOLERANCE)).encode()
    return hashlib.sha256(desc + _march_source()).hexdigest()[:20]


def references_dir() -> Path | None:
    """The folder of the reference caches: ``references/`` of the toolkit's one cache folder
    (``solver.cache_guard.cache_root``, moved by ``SPHVERIFY_CACHE_DIR``); None when it cannot
    be made (the reference then marches in memory only)."""
    try:
        from solver.cache_guard import cache_root

        folder = cache_root() / "references"
        folder.mkdir(parents=True, exist_ok=True)
        return folder
    except OSError:
        return None


def prune_stale_references(folder: Path | None = None, keep: set | None = None,
                            older_than_s: float = 24 * 3600.0) -> list[Path]:
    """Remove cache folders of this reference made by another source of the march (their tag
    is not this source's) and untouched for ``older_than_s``; returns what was removed.
    ``keep``: folder names that stay. Called from ``Solution`` once a process."""
    import shutil

    import time

    folder = folder if folder is not None else references_dir()
    if folder is None:
        return []
    tag = _source_tag()
    removed = []
    now = time.time()
    for d in folder.glob("taylor_green_wc_*"):
        if not d.is_dir() or (keep and d.name in keep):
            continue
        try:  # untouched for a day: a checkout of another source may be using it now
            recent = now - max([d.stat().st_mtime] + [f.stat().st_mtime for f in d.iterdir()]) < older_than_s
        except OSError:
            continue
        if not d.name.endswith(f"_{tag}") and not recent:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


@lru_cache(maxsize=1)
def _source_tag() -> str:
    """Tag of the march's source in the cache folder names (folders of another tag: pruned)."""
    return hashlib.sha256(_march_source()).hexdigest()[:8]


def _checksum(header: bytes, arrays) -> str:
    """BLAKE2b of the header and the arrays' bytes (about 1 GB/s: a few ms per chunk)."""
    h = hashlib.blake2b(header, digest_size=32)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


class _Lock:
    """An exclusive advisory lock on ``path`` (``fcntl.flock``; released by the kernel if the
    holder dies). Where there is no ``fcntl`` it does nothing: the chunk files are still
    written by rename, so two writers can only duplicate work, never corrupt a file."""

    def __init__(self, path: Path | None):
        self.path, self.fd = path, None

    def __enter__(self):
        if self.path is None:
            return self
        try:
            import fcntl

            self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except (ImportError, OSError):
            if self.fd is not None:
                os.close(self.fd)
            self.fd = None
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def _sound_speed_squared(rho, c0, eos):
    """``p'(rho)``: ``c0^2`` (linear) or ``c0^2 (rho / rho0)^6`` (Tait, gamma 7, rho0 = 1)."""
    return c0 * c0 if eos == "linear" else c0 * c0 * rho**6


def _initial_density(p, c0, eos):
    """Inverse of the EOS for the pressure ``p`` (rho0 = 1, no background pressure)."""
    if eos == "linear":
        return 1.0 + p / (c0 * c0)
    return (1.0 + 7.0 * p / (c0 * c0)) ** (1.0 / 7.0)


class Solution:
    """Time marching of one ``WeaklyCompressibleTaylorGreen`` flow, evaluated on demand:
    ``velocity(pos, t)`` at any points and time, interpolated in time between stored nodes of
    the march (module constants ``NODE_EVERY``, ``STENCIL``). The march is extended by whole
    chunks of ``CHUNK_NODES`` nodes and, with ``cache=True``, each chunk is kept on disk with a
    checksum (``references_dir``): any later process asking for the same flow loads it. A
    chunk file that fails its checksum or does not parse is removed, reported once on stderr
    and recomputed. Deterministic: the nodes are those of whole base steps from t = 0."""

    def __init__(self, flow: WeaklyCompressibleTaylorGreen, cache: bool = True):
        self.flow = flow
        n = flow.modes
        self.n = n
        self.c0 = 1.0 / flow.mach
        self.nu = 1.0 / flow.re  # mu / rho0 with U = L = rho0 = 1
        x = np.arange(n) / n
        X, Y = np.meshgrid(x, x, indexing="ij")
        kx = 2.0 * np.pi * np.fft.fftfreq(n, 1.0 / n)
        ky = 2.0 * np.pi * np.fft.rfftfreq(n, 1.0 / n)
        self.KX, self.KY = np.meshgrid(kx, ky, indexing="ij")
        self.K2 = self.KX**2 + self.KY**2
        kcut = (2.0 / 3.0) * np.pi * n  # 2/3 of the Nyquist wavenumber
        self.keep = (np.abs(self.KX) < kcut) & (np.abs(self.KY) < kcut)
        shell = np.maximum(np.abs(np.fft.fftfreq(n, 1.0 / n))[:, None], np.arange(n // 2 + 1)[None, :])
        self.outer = self.keep & (shell == shell[self.keep].max())
        self._rows = np.flatnonzero(self.keep[:, 0])
        self._cols = np.flatnonzero(self.keep[0, :])
        row_m = np.rint(np.fft.fftfreq(n, 1.0 / n)[self._rows]).astype(int)
        self._top = int(self._cols.max())
        # kept rows of wavenumber 0 .. top and -1 .. -top (in that order), for ``_evaluate``
        self._pos_rows = np.array([int(np.flatnonzero(row_m == m)[0]) for m in range(self._top + 1)])
        self._neg_rows = np.array([int(np.flatnonzero(row_m == -m)[0]) for m in range(1, self._top + 1)])
        k = 2.0 * np.pi
        u = -np.cos(k * X) * np.sin(k * Y)
        v = np.sin(k * X) * np.cos(k * Y)
        p = -0.25 * (np.cos(2 * k * X) + np.cos(2 * k * Y))
        rho = _initial_density(p, self.c0, flow.eos)
        self._initial = np.array([self._forward(f) for f in (rho, u, v)])
        self.dt = base_step(flow.re, flow.mach, n)
        self.node_dt = NODE_EVERY * self.dt
        self.tail = 0.0
        self._chunks: list[np.ndarray] = []  # (CHUNK_NODES, 2, rows, cols) kept u, v coefficients
        self._next_state = self._initial  # full state at node len(_chunks) * CHUNK_NODES
        self._unresolved_at: int | None = None  # first node known to fail the tail check
        self.steps_marched = 0  # RK4 steps this object computed (not loaded)
        self._thread_lock = threading.Lock()
        self.chunks_loaded = 0
        self._key = _flow_key(flow)
        folder = references_dir() if cache else None
        self._dir = folder / f"taylor_green_wc_{self._key}_{_source_tag()}" if folder is not None else None
        if self._dir is not None:
            try:
                self._dir.mkdir(exist_ok=True)
            except OSError:
                self._dir = None
        if self._dir is not None and "pruned" not in _warned:
            _warned.add("pruned")
            prune_stale_references(self._dir.parent)
        self._read_unresolved_marker()

    # ---------------------------------------------------------------- the disk cache
    def _chunk_path(self, k: int) -> Path:
        return self._dir / f"chunk_{k:06d}.npz"

    def _header(self, k: int) -> bytes:
        return repr((self._key, k, self.n, CHUNK_NODES, NODE_EVERY)).encode()

    def _discard(self, path: Path, why: str):
        try:
            path.unlink()
        except OSError:
            pass
        if str(path) not in _warned:
            _warned.add(str(path))
            import sys

            print(f"sphverify: discarded the reference cache file {path} ({why}); recomputing it", file=sys.stderr)

    def _load_chunk(self, k: int):
        """(nodes, next state) of chunk ``k`` from disk, or None (missing, corrupt: removed)."""
        if self._dir is None:
            return None
        path = self._chunk_path(k)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                nodes, nxt, tail = z["nodes"], z["next_state"], z["tail"]
                header, checksum = bytes(z["header"]), str(z["checksum"])
        except Exception as e:  # noqa: BLE001 - a file that does not load is a miss, never fatal
            self._discard(path, f"unreadable: {type(e).__name__}")
            return None
        shape = (CHUNK_NODES, 2, len(self._rows), len(self._cols))
        if header != self._header(k) or nodes.shape != shape or nxt.shape != self._initial.shape:
            self._discard(path, "made for another flow or format")
            return None
        if checksum != _checksum(header, (nodes, nxt, tail)):
            self._discard(path, "checksum mismatch: corrupt or edited")
            return None
        return nodes, nxt, float(tail)

    def _save_chunk(self, k: int, nodes, nxt, tail):
        """Write chunk ``k`` atomically (temporary file + rename); a failure to write (a full or
        read-only disk) only costs a later process the march."""
        if self._dir is None:
            return
        path = self._chunk_path(k)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp.npz")
        header = self._header(k)
        try:
            tail = np.array(tail)
            np.savez(tmp, nodes=nodes, next_state=nxt, tail=tail, header=np.frombuffer(header, dtype=np.uint8),
                     checksum=np.array(_checksum(header, (nodes, nxt, tail))))
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)

    def _marker_path(self) -> Path | None:
        return self._dir / "unresolved.txt" if self._dir is not None else None

    def _read_unresolved_marker(self):
        path = self._marker_path()
        if path is not None and path.is_file():
            try:
                self._unresolved_at = int(path.read_text().split()[0])
            except (OSError, ValueError, IndexError):
                self._unresolved_at = None

    def _write_unresolved_marker(self, node: int):
        path = self._marker_path()
        if path is None:
            return
        tmp = path.with_name(f".unresolved.{os.getpid()}.tmp")
        try:
            tmp.write_text(f"{node}\n")
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)

    # ---------------------------------------------------------------- marching
    def _forward(self, f):
        return np.fft.rfft2(f) * self.keep

    def _backward(self, fh):
        return np.fft.irfft2(fh, s=(self.n, self.n))

    def _rhs(self, s):
        """Spectral right-hand side of (rho, u, v); products in physical space, 2/3-truncated."""
        rh, uh, vh = s
        d = self._backward
        rho, u, v = d(rh), d(uh), d(vh)
        ik_x, ik_y = 1j * self.KX, 1j * self.KY
        ux, uy, vx, vy = d(ik_x * uh), d(ik_y * uh), d(ik_x * vh), d(ik_y * vh)
        rx, ry = d(ik_x * rh), d(ik_y * rh)
        lu, lv = d(-self.K2 * uh), d(-self.K2 * vh)
        a2 = _sound_speed_squared(rho, self.c0, self.flow.eos)
        inv_rho = 1.0 / rho
        drho = -(u * rx + v * ry) - rho * (ux + vy)
        du = -(u * ux + v * uy) - a2 * rx * inv_rho + self.nu * inv_rho * lu
        dv = -(u * vx + v * vy) - a2 * ry * inv_rho + self.nu * inv_rho * lv
        return np.array([self._forward(drho), self._forward(du), self._forward(dv)])

    def _rk4(self, s, h):
        k1 = self._rhs(s)
        k2 = self._rhs(s + 0.5 * h * k1)
        k3 = self._rhs(s + 0.5 * h * k2)
        k4 = self._rhs(s + h * k3)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def initial_state(self):
        """Spectral state (rho, u, v) at t = 0."""
        return self._initial.copy()

    def _march_chunk(self, k: int):
        """Nodes of chunk ``k`` from the state at its first node (``_next_state``)."""
        nodes = np.empty((CHUNK_NODES, 2, len(self._rows), len(self._cols)), dtype=complex)
        s = self._next_state
        tail = 0.0
        for j in range(CHUNK_NODES):
            node = k * CHUNK_NODES + j
            if not np.all(np.isfinite(s)):
                raise FloatingPointError(f"weakly-compressible Taylor-Green reference (Re {self.flow.re:g}, "
                                         f"Ma {self.flow.mach:g}) went unstable before t = {node * self.node_dt:g}")
            try:
                tail = max(tail, self._check_resolved(s, node * self.node_dt))
            except Unresolved:
                self._unresolved_at = node
                self._write_unresolved_marker(node)
                raise
            nodes[j] = s[1:, self._rows][:, :, self._cols]
            for _ in range(NODE_EVERY):
                s = self._rk4(s, self.dt)
            self.steps_marched += NODE_EVERY
        return nodes, s, tail

    def _ensure_nodes(self, count: int):
        """Make nodes ``0 .. count - 1`` available: load chunks from disk or march them (under
        the flow's lock, so two processes never march the same chunk)."""
        with self._thread_lock:  # runs of one flow may share this object from several threads
            self._ensure_nodes_locked(count)

    def _ensure_nodes_locked(self, count: int):
        if self._unresolved_at is not None and count > self._unresolved_at:
            raise self._unresolved_error(self._unresolved_at * self.node_dt)
        while len(self._chunks) * CHUNK_NODES < count:
            k = len(self._chunks)
            got = self._load_chunk(k)
            if got is None:
                with _Lock(self._dir / "lock" if self._dir is not None else None):
                    got = self._load_chunk(k)  # another process may have marched it meanwhile
                    self._read_unresolved_marker()
                    if got is None:
                        if self._unresolved_at is not None and count > self._unresolved_at:
                            raise self._unresolved_error(self._unresolved_at * self.node_dt)
                        got = self._march_chunk(k)
                        self._save_chunk(k, *got)
            else:
                self.chunks_loaded += 1
            self.tail = max(self.tail, got[2])
            self._chunks.append(got[0])
            self._next_state = got[1]

    def _node(self, i: int) -> np.ndarray:
        return self._chunks[i // CHUNK_NODES][i % CHUNK_NODES]

    def coefficients(self, t: float) -> np.ndarray:
        """Kept spectral coefficients (u, v) at time ``t`` >= 0: the Lagrange interpolant of
        the ``STENCIL`` nodes around ``t`` (the node itself at a node's time)."""
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"t: must be >= 0 and finite, got {t!r}")
        x = t / self.node_dt
        i0 = max(0, int(math.floor(x)) - STENCIL // 2 + 1)
        self._ensure_nodes(i0 + STENCIL)
        out = np.zeros_like(self._node(0))
        for j in range(STENCIL):
            w = 1.0
            for m in range(STENCIL):
                if m != j:
                    w *= (x - (i0 + m)) / (j - m)
            if w != 0.0:
                out += w * self._node(i0 + j)
        return out

    def _check_resolved(self, s, t) -> float:
        """The largest outer-shell |coefficient| of u, v relative to the largest (returned);
        ``Unresolved`` above ``TAIL_TOLERANCE``."""
        mag = np.abs(s[1:]).max(axis=0)
        tail = float(mag[self.outer].max() / mag.max())
        self.tail = max(self.tail, tail)
        if tail > TAIL_TOLERANCE:
            raise Unresolved(f"weakly-compressible Taylor-Green reference not resolved at t = {t:g} with "
                             f"{self.n} modes (outer-band coefficient {tail:.1e} of the largest, tolerance "
                             f"{TAIL_TOLERANCE:g}): use more modes, or run the case with --reference none")
        return tail

    def _unresolved_error(self, t):
        return Unresolved(f"weakly-compressible Taylor-Green reference not resolved from t = {t:g} with "
                          f"{self.n} modes (recorded by an earlier march; tolerance {TAIL_TOLERANCE:g}): use "
                          "more modes, or run the case with --reference none")

    def _evaluate(self, c, pos):
        """Trigonometric interpolant of kept coefficients ``c`` (fields x rows x cols) at ``pos``
        (N x 2): ``sum_jk c_jk e^{2 pi i (m_j x + m_k y)}`` with the rfft's conjugate half
        (columns k > 0 twice, real part). The exponentials are integer powers of
        ``e^{2 pi i x}`` (one complex exponential per point and direction); the rows of
        negative wavenumber use the conjugate powers."""
        px, py = self._powers(pos[:, 0]), self._powers(pos[:, 1])
        weight = np.where(self._cols == 0, 1.0, 2.0)[None, :]
        out = []
        for f in c:
            fw = f * weight
            # a compiled loop, not BLAS: a BLAS product's rounding depends on its thread count
            # (measured: 186 of 6800 entries of a 400x33 @ 33x17 complex product differ between
            # OPENBLAS_NUM_THREADS 1 and 2), and the reference must give the same numbers in a
            # sweep's workers, on a Dask cluster and in the user's own process
            out.append(_interpolant(px, np.ascontiguousarray(fw[self._pos_rows]),
                                    np.ascontiguousarray(fw[self._neg_rows]), py))
        return np.array(out) / (self.n * self.n)

    def _powers(self, x):
        """``e^{2 pi i m x}`` (points x (top + 1)) for m = 0 .. top, the largest kept wavenumber."""
        p = np.empty((len(x), self._top + 1), dtype=complex)
        p[:, 0] = 1.0
        p[:, 1:] = np.exp(2j * np.pi * x)[:, None]
        np.cumprod(p[:, 1:], axis=1, out=p[:, 1:])
        return p

    def velocity(self, pos, t: float) -> np.ndarray:
        """Velocity (N x 2) of the weakly-compressible flow at points ``pos`` (N x 2) and ``t``."""
        c = self.coefficients(t)
        return self._evaluate(c, np.asarray(pos, dtype=float)).T


@njit(cache=True)
def _interpolant(px, pos_rows, neg_rows, py):
    """``Re sum_a py[p, a] (sum_j px[p, j] P[j, a] + conj(sum_j px[p, j + 1] conj(Q[j, a])))``
    for each point ``p``: the trigonometric interpolant of ``_evaluate`` with ``P`` the kept rows
    of wavenumber 0 .. top and ``Q`` those of -1 .. -top, summed in a fixed order."""
    n, cols = px.shape[0], pos_rows.shape[1]
    out = np.empty(n)
    for p in range(n):
        s = 0.0
        for a in range(cols):
            acc = 0j
            for j in range(pos_rows.shape[0]):
                acc += px[p, j] * pos_rows[j, a]
            neg = 0j
            for j in range(neg_rows.shape[0]):
                neg += px[p, j + 1] * np.conj(neg_rows[j, a])
            s += ((acc + np.conj(neg)) * py[p, a]).real
        out[p] = s
    return out


@lru_cache(maxsize=8)
def solution(re: float, mach: float, eos: str = "linear", modes: int = MODES) -> Solution:
    """The (cached) ``Solution`` of one flow: runs of the same Re, Ma and EOS share it."""
    return Solution(WeaklyCompressibleTaylorGreen(float(re), float(mach), eos, int(modes)))


def mode_ladder():
    """The numbers of modes ``reference_velocity`` tries, in order: ``MODES`` up by 1.5x to
    ``MAX_MODES``."""
    modes, out = MODES, [MODES]
    while modes < MAX_MODES:
        modes = min(MAX_MODES, 2 * int(round(0.75 * modes)))
        out.append(modes)
    return out


_SECONDS = [0.0]


def seconds_spent() -> float:
    """Wall seconds this process has spent in ``reference_velocity`` (the run's
    ``reference_time_s`` is the difference over the run)."""
    return _SECONDS[0]


def reference_velocity(re: float, mach: float, eos: str, pos, t: float) -> np.ndarray:
    """Velocity of the weakly-compressible flow at ``pos`` and ``t``, with as many modes as it
    needs: from ``MODES`` up by 1.5x while the outermost shell is above ``TAIL_TOLERANCE``
    (``Unresolved`` beyond ``MAX_MODES``)."""
    import time

    t0 = time.perf_counter()
    try:
        for modes in mode_ladder():
            try:
                return solution(re, mach, eos, modes).velocity(pos, t)
            except Unresolved:
                if modes >= MAX_MODES:
                    raise
    finally:
        _SECONDS[0] += time.perf_counter() - t0


# --------------------------------------------------------------------------------------------
# Cost, before any work

#: Largest Re at which ``MODES`` resolve the flow at Ma <= 0.1 (measured with 48 modes to t = 2:
#: largest outer-shell coefficient 2.5e-10 at Re 100, 2.9e-8 at Re 200, 4.1e-7 at Re 400, all
#: relative to the largest, against ``TAIL_TOLERANCE`` 1e-8). Above it (or above Ma 0.1) the
#: cost estimate counts every step of the whole mode ladder.
RE_RESOLVED_AT_MODES = 150.0
MACH_RESOLVED_AT_MODES = 0.1
_STEP_SECONDS: dict = {}


def measured_step_seconds(modes: int, mach: float = 0.1, eos: str = "linear") -> float:
    """Wall seconds of one RK4 step at ``modes`` in this process now (the best of 3 after one
    warm-up, about 10 ms at 48 modes and 0.2 s at 192; remembered per ``modes``)."""
    import time

    if modes not in _STEP_SECONDS:
        sol = Solution(WeaklyCompressibleTaylorGreen(100.0, mach, eos, modes), cache=False)
        s = sol._rk4(sol._initial, sol.dt)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            s = sol._rk4(s, sol.dt)
            best = min(best, time.perf_counter() - t0)
        _STEP_SECONDS[modes] = best
    return _STEP_SECONDS[modes]


@dataclass(frozen=True)
class ReferenceCost:
    """What the reference of one run still has to march: ``steps[modes]`` RK4 steps per level
    of the mode ladder it is expected to use, and their estimated wall time."""

    steps: dict
    seconds: float
    step_seconds: float  # one 48-mode step, measured (or bounded, see ``estimate_cost``)
    escalates: bool
    step_source: str = "measured here"

    def describe(self) -> str:
        levels = " + ".join(f"{s:,} at {m} modes" for m, s in self.steps.items() if s)
        size = {"measured here": "about", "an optimistic bound": "at least", "a pessimistic bound": "at most"}
        ladder = (f", every level of the mode ladder counted (48 modes resolve Re <= {RE_RESOLVED_AT_MODES:g}, "
                  f"Ma <= {MACH_RESOLVED_AT_MODES:g})" if self.escalates else "")
        return (f"{size.get(self.step_source, 'about')} {self.seconds:.3g} s: RK4 steps {levels or 'none'}{ladder}, "
                f"{self.step_seconds * 1e3:.2g} ms a {MODES}-mode step ({self.step_source})")


def _cached_nodes(flow: WeaklyCompressibleTaylorGreen) -> tuple[int, int | None]:
    """(nodes on disk from t = 0 without a gap, first node known unresolved or None)."""
    folder = references_dir()
    if folder is None:
        return 0, None
    d = folder / f"taylor_green_wc_{_flow_key(flow)}_{_source_tag()}"
    k = 0
    while (d / f"chunk_{k:06d}.npz").is_file():
        k += 1
    bad = None
    try:
        bad = int((d / "unresolved.txt").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        pass
    return k * CHUNK_NODES, bad


def estimate_cost(re: float, mach: float, eos: str, t_end: float, budget_s: float | None = None) -> ReferenceCost:
    """Steps and wall time the reference still needs to reach ``t_end`` (what the disk cache
    already holds is free). Each ladder level the flow is expected to need is counted in full
    (an upper bound: a level that fails stops early); the cost of a step is measured here,
    scaled from ``MODES`` by ``(modes / MODES)^2 log(modes) / log(MODES)`` (FFT work). With a
    ``budget_s`` the measurement is skipped when an optimistic (0.5 ms a step) or pessimistic
    (50 ms) bound already decides."""
    ladder = mode_ladder()
    escalates = re > RE_RESOLVED_AT_MODES or mach > MACH_RESOLVED_AT_MODES
    steps = {}
    for modes in ladder:
        flow = WeaklyCompressibleTaylorGreen(float(re), float(mach), eos, modes)
        have, bad = _cached_nodes(flow)
        need = int(math.ceil(t_end / (NODE_EVERY * base_step(re, mach, modes)))) + STENCIL
        if bad is not None and bad < need:
            steps[modes] = 0  # known to fail before t_end: skipped at once
            continue
        steps[modes] = max(0, need - have) * NODE_EVERY
        if (bad is None and have >= need) or not escalates:
            break  # on disk already, or expected to resolve the flow
    scale = {m: (m / MODES) ** 2 * math.log(m) / math.log(MODES) for m in ladder}
    work = sum(scale[m] * s for m, s in steps.items())
    if work == 0:
        return ReferenceCost(steps, 0.0, 0.0, escalates)
    if budget_s is not None and work * 0.5e-3 > budget_s:
        return ReferenceCost(steps, work * 0.5e-3, 0.5e-3, escalates, "an optimistic bound")
    if budget_s is not None and work * 50e-3 < budget_s:
        return ReferenceCost(steps, work * 50e-3, 50e-3, escalates, "a pessimistic bound")
    step = measured_step_seconds(MODES, mach, eos)
    return ReferenceCost(steps, work * step, step, escalates)
