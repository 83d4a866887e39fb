"""Embedded MPC solvers for the linear-quadratic variant of a task, compiled and timed in C beside ``mu_0``.

The variant (:data:`LQ_VARIANT`): the task's error dynamics ``x' = A x - B u`` (with the constant-acceleration
predictor, the target's acceleration is part of ``x``, a mode no command moves), the quadratic ``c(u) = r |u|^2``
and the box ``|u_j| <= U``, the problem an embedded engineer would hand to a QP solver. Three peers, each in the formulation
it is written for:

``daqp``     the condensed dense QP in the ``T m`` commands (:func:`condensed_qp`) by DAQP's dual active-set
             method (Arnstrom, Bemporad, Axehill, IEEE TAC 67(8), 2022), warm-started from the previous working set;
``osqp``     the same condensed QP by OSQP's code generator (ADMM, Stellato et al., Math. Prog. Comp. 12,
             2020), warm-started from the previous primal-dual pair (on the stage-wise sparse form of this
             task, its ADMM needs 10-100 times the iterations for the same accuracy);
``tinympc``  the stage-wise problem by TinyMPC's ADMM with a cached stationary Riccati gain (Nguyen, Schoedel et
             al., ICRA 2024). Its terminal weight is not the task's ``Q_f`` but its cached cost-to-go (see
             :func:`tinympc_terminal_weight`), so it solves a neighbouring problem; the stage weights are the
             task's (passed as ``Q/r - rho I``, ``1 - rho``: TinyMPC 0.0.8 adds ``rho I`` to them at setup and
             again in its cache, on top of the ADMM penalty).

All three are QP solvers: none takes the quartic or log-cosh ``c(u)``. TinyMPC cannot solve them at all (its gain
is cached for one fixed quadratic ``R``); DAQP and OSQP only within an outer sequential-QP loop that refactors the
Hessian at every iteration, which the timings here do not include.

Sources come from the package registry: DAQP and TinyMPC from their PyPI source distributions (``pip download
--no-binary <package>``), OSQP from the code generator of the installed ``osqp`` wheel. Libraries are compiled once
into a cache directory that outlives the process (:func:`default_cache`: ``~/.cache/rhnc/peers/<key>``, the key
a hash of the source versions, compiler flags and compiler versions, so a changed compiler or flag rebuilds);
:func:`build_harness` writes the problem data and links one timing harness (``harness.c`` beside this module)
with the peers and, optionally, the generated ``mu_0``.

This is benchmark code, not part of the ``rhnc`` package: the benchmarks and tests import it with
``benchmarks/`` on ``sys.path`` (``from peers import embedded``).

>>> exe = build_harness(problem, "build/peers", controller=ctrl)        # doctest: +SKIP
>>> runs = run_harness(exe, states, repeat=20)                            # doctest: +SKIP
>>> runs["daqp"].u, runs["daqp"].times_ns                                 # doctest: +SKIP
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear

from rhnc.export import export_c
from rhnc.export.c_harness import CFLAGS

__all__ = [
    "LQ_VARIANT",
    "PEERS",
    "SOURCES",
    "PeerBuildError",
    "PeerRun",
    "PeerSettings",
    "box_qp_optimum",
    "build_harness",
    "condensed_least_squares",
    "condensed_qp",
    "default_cache",
    "run_harness",
    "tinympc_terminal_weight",
]

PEERS = ("daqp", "osqp", "tinympc")
# The linear-quadratic variant of a tracking task (config overrides): the quadratic c(u), the task's box.
LQ_VARIANT = {"cost.energy": "quadratic"}
SOURCES = {"daqp": "0.11.0", "tinympc": "0.0.8"}  # PyPI source distributions the peers are built from
_OPT = ("-O3",)
_DAQP_FLAGS = ("-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math")  # as DAQP's setup.py
_TINY_FLAGS = ("-O3", "-DNDEBUG", "-std=c++17")  # NDEBUG: no Eigen run-time assertions
HERE = Path(__file__).resolve().parent  # the peers' C sources and the harness


class PeerBuildError(RuntimeError):
    """A peer's sources could not be fetched or compiled (the message says which and how to fix it)."""


@dataclass(frozen=True)
class PeerSettings:
    """Solver settings of the peers (each solver's defaults except where noted).

    Attributes
    ----------
    osqp_eps
        OSQP's absolute and relative tolerance (default 1e-3 is far from the optimum).
    osqp_rho
        OSQP's ADMM step ``rho`` (fixed: the generated code in vector mode cannot refactor).
    osqp_check
        OSQP's termination check interval (default 25: never fewer than 25 iterations).
    tinympc_rho
        TinyMPC's ADMM penalty, in its scaling of the problem (``R = 1``, ``Q = Q_task / r``).
    tinympc_tol
        TinyMPC's primal and dual residual tolerance.
    tinympc_max_iter
        TinyMPC's iteration limit.
    """

    osqp_eps: float = 1e-6
    osqp_rho: float = 0.1
    osqp_check: int = 5
    tinympc_rho: float = 1.0
    tinympc_tol: float = 1e-7
    tinympc_max_iter: int = 2000


def condensed_least_squares(problem) -> tuple[np.ndarray, np.ndarray]:
    """``(M, G)`` with the cost of the command sequence ``U`` ``(T m,)`` from ``x0`` equal to ``|M U + G x0|^2``.

    The states are affine in the commands, ``x_k = A^k x0 - sum_{j<k} A^{k-1-j} B u_j``, so the cost
    ``sum_k r |u_k|^2 + |x_{k+1}|^2_{W_{k+1}}`` is one least-squares residual: ``M`` ``(T m + T n, T m)``,
    ``G`` ``(T m + T n, n)``.
    """
    A, B, T, n, m = problem.A, problem.B, problem.horizon, problem.n, problem.m
    W = np.sqrt(problem.state_weights())
    M = np.zeros((T * (m + n), T * m))
    G = np.zeros((T * (m + n), n))
    M[: T * m] = np.sqrt(problem.r) * np.eye(T * m)
    powers = [np.linalg.matrix_power(A, k) for k in range(T + 1)]
    for k in range(1, T + 1):
        rows = slice(T * m + (k - 1) * n, T * m + k * n)
        for j in range(k):
            M[rows, j * m : (j + 1) * m] = -W[k - 1][:, None] * (powers[k - 1 - j] @ B)
        G[rows] = W[k - 1][:, None] * powers[k]
    return M, G


def condensed_qp(problem) -> tuple[np.ndarray, np.ndarray]:
    """``(H, F)``: the condensed QP ``min 0.5 U'HU + (F x0)'U`` ``s.t. |U| <= U_max``, the task's minimiser.

    ``H = 2 M'M / s``, ``F = 2 M'G / s`` from :func:`condensed_least_squares`, scaled by ``s`` = the largest
    diagonal entry of ``2 M'M`` so that the solvers' absolute tolerances see numbers of order one.
    """
    M, G = condensed_least_squares(problem)
    H = 2.0 * M.T @ M
    s = float(np.max(np.diag(H)))
    return H / s, 2.0 * M.T @ G / s


def box_qp_optimum(problem, x0: np.ndarray) -> np.ndarray:
    """The exact optimum ``(T, m)`` of the linear-quadratic variant with the box, from ``x0`` ``(n,)``.

    A bounded least-squares problem (:func:`condensed_least_squares`) solved by SciPy's BVLS active-set method,
    independent of the peers.
    """
    M, G = condensed_least_squares(problem)
    res = lsq_linear(M, -G @ x0, bounds=(-problem.u_max, problem.u_max), method="bvls", tol=1e-14)
    return res.x.reshape(problem.horizon, problem.m)


def tinympc_terminal_weight(P_inf: np.ndarray, rho: float, r: float) -> np.ndarray:
    """The terminal weight of the problem TinyMPC solves, given its cached ``P_inf``, penalty ``rho`` and ``r``.

    ADMM adds ``rho/2 |x - v + g|^2`` to every stage, and TinyMPC's terminal cost-to-go is the stationary
    Riccati solution ``P_inf`` of the penalised problem: without the penalty, the terminal weight is
    ``P_inf - rho I`` in TinyMPC's scaling (``R = 1``), ``r (P_inf - rho I)`` in the task's (``R = r``).
    """
    return r * (P_inf - rho * np.eye(len(P_inf)))


def _c_array(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "}"


def _data_header(problem, settings: PeerSettings) -> str:
    H, F = condensed_qp(problem)
    rho = settings.tinympc_rho
    T, n, m = problem.horizon, problem.n, problem.m
    lines = [
        "/* peer_data.h: the linear-quadratic MPC problem, written by benchmarks/peers/embedded.py. */",
        "#ifndef PEER_DATA_H",
        "#define PEER_DATA_H",
        f"#define PEER_N {n}",
        f"#define PEER_M {m}",
        f"#define PEER_T {T}",
        f"#define PEER_NU {T * m}",
        f"#define PEER_U_MAX {float(problem.u_max)!r}",
        f"static const double PEER_H[{T * m * T * m}] = {_c_array(H)};",
        f"static const double PEER_F[{T * m * n}] = {_c_array(F)};",
        f"static const double PEER_A[{n * n}] = {_c_array(problem.A)};",
        f"static const double PEER_B[{n * m}] = {_c_array(-problem.B)};  /* x' = A x + PEER_B u */",
        f"static const double PEER_TINY_Q[{n}] = {_c_array(problem.q / problem.r - rho)};",
        f"#define PEER_TINY_R {1.0 - rho!r}",
        f"#define PEER_TINY_RHO {float(settings.tinympc_rho)!r}",
        f"#define PEER_TINY_TOL {float(settings.tinympc_tol)!r}",
        f"#define PEER_TINY_MAX_ITER {int(settings.tinympc_max_iter)}",
        "#endif",
    ]
    return "\n".join(lines) + "\n"


def _run(cmd: list[str], what: str, cwd: Path | None = None) -> None:
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=cwd)
    if proc.returncode:
        raise PeerBuildError(f"{what} failed ({' '.join(cmd[:3])} ...):\n{proc.stderr[-2000:]}")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise PeerBuildError(f"the embedded MPC peers need {name!r} (Debian: apt-get install -y build-essential)")
    return path


def _compiler_version(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        return f"{name}: missing"  # reported by _tool when it is needed
    return subprocess.run([path, "--version"], check=False, capture_output=True, text=True).stdout.split("\n")[0]


def default_cache() -> Path:
    """The build cache: ``$XDG_CACHE_HOME/rhnc/peers/<key>`` (``~/.cache`` by default), kept between runs.

    The key hashes what the cached objects depend on (:data:`SOURCES`, the compiler flags, the gcc and g++
    versions), so a new compiler or flag builds into a fresh folder instead of linking stale objects.
    """
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    facts = [sorted(SOURCES.items()), _DAQP_FLAGS, _TINY_FLAGS, _compiler_version("gcc"), _compiler_version("g++")]
    key = hashlib.sha256(json.dumps(facts).encode()).hexdigest()[:16]
    return base / "rhnc" / "peers" / key


@contextmanager
def _locked(cache: Path):
    """Hold ``cache``'s lock: test workers and benchmarks running at once build each library once, in turn."""
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def fetch_sdist(package: str, cache: Path) -> Path:
    """The unpacked PyPI source distribution ``package==SOURCES[package]`` under ``cache`` (downloaded once)."""
    version = SOURCES[package]
    root = cache / f"{package}-{version}"
    if (root / "PKG-INFO").is_file():
        return root
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        _run(
            [
                sys.executable,
                "-m",
                "pip",
                "download",
                "--quiet",
                "--no-binary",  # the source distribution of this package only: its build tools come as wheels
                package,
                "--no-deps",
                f"{package}=={version}",
                "-d",
                tmp,
            ],
            f"downloading the {package} {version} sources from PyPI "
            "(needs network access once; the unpacked sources are cached in " + str(cache) + ")",
        )
        (archive,) = Path(tmp).glob(f"{package}-{version}.tar.gz")
        with tarfile.open(archive) as tar:
            tar.extractall(tmp, filter="data")
        shutil.move(str(Path(tmp) / f"{package}-{version}"), root)
    return root


def _objects(
    name: str,
    sources: list[Path],
    compiler: str,
    flags: tuple[str, ...],
    includes: list[Path],
    out: Path,
    reuse: bool = False,
) -> list[Path]:
    """Compile ``sources`` into ``out``; ``reuse``: keep objects already there (a library's, in the cache)."""
    out.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in sources:
        obj = out / (src.stem + ".o")
        if not (reuse and obj.is_file()):
            _run(
                [compiler, *flags, *(f"-I{i}" for i in includes), "-c", str(src), "-o", str(obj)],
                f"compiling {name} ({src.name})",
            )
        objs.append(obj)
    return objs


def _daqp_objects(cache: Path) -> tuple[list[Path], Path]:
    csrc = fetch_sdist("daqp", cache) / "csrc"
    objs = _objects(
        "DAQP",
        sorted((csrc / "src").glob("*.c")),
        _tool("gcc"),
        _DAQP_FLAGS,
        [csrc / "include"],
        cache / f"obj-daqp-{SOURCES['daqp']}",
        reuse=True,
    )
    return objs, csrc / "include"


def _tinympc_objects(cache: Path) -> tuple[list[Path], list[Path]]:
    tiny = fetch_sdist("tinympc", cache) / "tinympc" / "TinyMPC"
    includes = [tiny / "include" / "Eigen", tiny / "src" / "tinympc"]
    sources = [tiny / "src" / "tinympc" / f"{f}.cpp" for f in ("admm", "tiny_api", "rho_benchmark")]
    return _objects(
        "TinyMPC", sources, _tool("g++"), _TINY_FLAGS, includes, cache / f"obj-tinympc-{SOURCES['tinympc']}", reuse=True
    ), includes


def _osqp_objects(problem, settings: PeerSettings, out: Path) -> tuple[list[Path], list[Path]]:
    """OSQP's generated workspace for this problem and its embedded sources, compiled in ``out/osqp``."""
    try:
        import osqp
    except ImportError as exc:
        raise PeerBuildError("the OSQP peer needs the osqp package: pip install 'rhnc[peers]'") from exc
    import scipy.sparse as sp

    H, _ = condensed_qp(problem)
    size, bound = len(H), np.full(len(H), problem.u_max)
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(H, format="csc"),
        np.zeros(size),
        sp.eye(size, format="csc"),
        -bound,
        bound,
        eps_abs=settings.osqp_eps,
        eps_rel=settings.osqp_eps,
        rho=settings.osqp_rho,
        adaptive_rho=False,
        polishing=False,
        verbose=False,
        max_iter=20000,
        check_termination=settings.osqp_check,
    )
    folder = out / "osqp"
    solver.codegen(str(folder), prefix="peer_osqp_", extension_name=None, force_rewrite=True)
    includes = [folder / "inc" / "public", folder / "inc" / "private", folder]
    sources = sorted((folder / "src").glob("*.c")) + [folder / "peer_osqp_workspace.c"]
    return _objects("OSQP", sources, _tool("gcc"), _OPT, includes, folder / "obj"), includes


def build_harness(
    problem,
    out_dir: str | Path,
    controller=None,
    peers: tuple[str, ...] = PEERS,
    settings: PeerSettings = PeerSettings(),
    cache: str | Path | None = None,
) -> Path:
    """Compile the timing harness for ``problem`` with ``peers`` (and ``controller``'s ``mu_0``); returns it.

    Parameters
    ----------
    problem
        A :class:`rhnc.problems.cartesian.CartesianProblem`; its ``c(u)`` is taken as ``r |u|^2`` (the linear-quadratic variant).
    out_dir
        Where the problem's files and the executable go.
    controller
        A :class:`rhnc.policy.runtime.Controller` whose generated C ``mu_0`` is timed beside the peers, or None.
    peers
        A subset of :data:`PEERS`.
    settings
        The solvers' settings.
    cache
        Where the downloaded sources and the compiled libraries are kept (default: :func:`default_cache`).
    """
    unknown = set(peers) - set(PEERS)
    if unknown:
        raise ValueError(f"unknown peers {sorted(unknown)}; allowed: {PEERS}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache) if cache is not None else default_cache()
    with _locked(cache):  # the libraries, fetched and compiled once per cache
        daqp = _daqp_objects(cache) if "daqp" in peers else None
        tiny = _tinympc_objects(cache) if "tinympc" in peers else None
    (out / "peer_data.h").write_text(_data_header(problem, settings))
    gcc, objs, defines = _tool("gcc"), [], []
    if controller is not None:
        export_c(controller, out, name="rhnc_mu0", precision="double")
        objs += _objects("mu_0", [out / "rhnc_mu0.c"], gcc, CFLAGS, [out], out / "obj")
        defines.append("-DPEER_MU0")
    if daqp is not None:
        lib, include = daqp
        (out / "daqp_peer.c").write_text((HERE / "daqp_peer.c").read_text())
        objs += lib + _objects("the DAQP peer", [out / "daqp_peer.c"], gcc, _OPT, [include, out], out / "obj")
        defines.append("-DPEER_DAQP")
    if "osqp" in peers:
        lib, includes = _osqp_objects(problem, settings, out)
        (out / "osqp_peer.c").write_text((HERE / "osqp_peer.c").read_text())
        objs += lib + _objects("the OSQP peer", [out / "osqp_peer.c"], gcc, _OPT, [*includes, out], out / "obj")
        defines.append("-DPEER_OSQP")
    if tiny is not None:
        lib, includes = tiny
        (out / "tinympc_peer.cpp").write_text((HERE / "tinympc_peer.cpp").read_text())
        objs += lib + _objects(
            "the TinyMPC peer", [out / "tinympc_peer.cpp"], _tool("g++"), _TINY_FLAGS, [*includes, out], out / "obj"
        )
        defines.append("-DPEER_TINYMPC")
    (out / "harness.c").write_text((HERE / "harness.c").read_text())
    objs += _objects("the harness", [out / "harness.c"], gcc, ("-std=c99", "-O2", *defines), [out], out / "obj")
    exe = out / "harness"
    _run([_tool("g++") if "tinympc" in peers else gcc, "-o", str(exe), *map(str, objs), "-lm"], "linking the harness")
    return exe


@dataclass(frozen=True)
class PeerRun:
    """One controller's results in a harness run.

    Attributes
    ----------
    u
        First command per state ``(N, m)`` (first pass).
    iterations
        Solver iterations per state ``(N,)`` (0 for ``mu0``; -1 where the solver reported a failure).
    times_ns
        Call times ``(R, N)`` [ns], timer included.
    """

    u: np.ndarray
    iterations: np.ndarray
    times_ns: np.ndarray


def run_harness(exe: str | Path, states: np.ndarray, repeat: int = 10) -> tuple[dict[str, PeerRun], dict]:
    """Run a harness from :func:`build_harness` on ``states`` ``(N, n)`` (consecutive control steps), ``repeat``
    passes; returns ``{controller: PeerRun}`` (``timer`` is the empty call: the timer's own cost) and what the
    harness printed (``tinympc_terminal``: TinyMPC's cached ``P_inf``, row-major)."""
    X = np.ascontiguousarray(states, np.float64)
    N, n = X.shape
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "x.bin").write_bytes(X.tobytes())
        proc = subprocess.run(
            [str(exe), str(repeat), str(Path(tmp) / "x.bin"), str(N), str(Path(tmp) / "out.bin")],
            check=False,
            capture_output=True,
            text=True,
            timeout=3600,
        )
        if proc.returncode:
            raise PeerBuildError(f"the peer harness failed (exit {proc.returncode}): {proc.stderr[-500:]}")
        raw = np.frombuffer((Path(tmp) / "out.bin").read_bytes(), np.uint8)
    meta = json.loads(proc.stdout)
    m = (raw.size // len(meta["controllers"]) - 4 * N - 8 * repeat * N) // (8 * N)
    runs, pos = {}, 0
    for name in meta["controllers"]:
        u = raw[pos : pos + 8 * N * m].view(np.float64).reshape(N, m)
        pos += 8 * N * m
        it = raw[pos : pos + 4 * N].view(np.intc)
        pos += 4 * N
        t = raw[pos : pos + 8 * repeat * N].view(np.float64).reshape(repeat, N)
        pos += 8 * repeat * N
        runs[name] = PeerRun(u=u.copy(), iterations=it.copy(), times_ns=t.copy())
    if "tinympc_terminal" in meta:
        meta["tinympc_terminal"] = np.array(meta["tinympc_terminal"]).reshape(n, n)
    return runs, meta
