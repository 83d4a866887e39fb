"""The pieces of a residual controller's law in C (rhnc.export.cstep.law, rhnc.export.cstep.chain) on their own.

The closed-form solve of ``J J^T + lambda^2 I`` against LAPACK's (numpy.linalg.solve) on well and badly conditioned
matrices in double and float; the chain's constant folding (no near-zero literal left in the written-out walk,
everything else unchanged). The law as a whole equals the NumPy runtime in tests/test_export.py and the whole step
the NumPy loop in tests/test_c_step.py.
"""

import re
import subprocess

import numpy as np
import pytest

from conftest import ROOT, require_program
from rhnc.config import load_config
from rhnc.export.c_harness import CFLAGS
from rhnc.export.cstep.chain import ROUND_TO_AXIS, _fixed, chain_jacobian_source
from rhnc.export.cstep.law import _adjugate_solve
from rhnc.factory import arm_for

SOLVE_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
static void solve(TYPE A[NC][NC], TYPE y[NC])
{
SOLVE
}
int main(int argc, char **argv)
{
    long n, k;
    int i, j;
    TYPE *all;
    FILE *f;
    if (argc != 4) return 2;
    n = atol(argv[1]);
    all = malloc((size_t)(n * NC * (NC + 1)) * sizeof *all);
    f = fopen(argv[2], "rb");
    if (!all || !f || fread(all, sizeof *all, (size_t)(n * NC * (NC + 1)), f) != (size_t)(n * NC * (NC + 1))) return 3;
    fclose(f);
    for (k = 0; k < n; ++k) { /* per case: A row by row (only its lower triangle is read), then v; v becomes y */
        TYPE A[NC][NC], *row = all + k * NC * (NC + 1);
        for (i = 0; i < NC; ++i) {
            for (j = 0; j < NC; ++j) A[i][j] = j <= i ? row[i * NC + j] : (TYPE)1e30; /* the upper triangle unread */
        }
        solve(A, row + NC * NC);
    }
    f = fopen(argv[3], "wb");
    if (!f || fwrite(all, sizeof *all, (size_t)(n * NC * (NC + 1)), f) != (size_t)(n * NC * (NC + 1))) return 4;
    fclose(f);
    return 0;
}
"""


def _c_solve(A: np.ndarray, v: np.ndarray, precision: str, tmp_path) -> np.ndarray:
    """The generated solve on the cases ``A`` ``(n, nc, nc)``, ``v`` ``(n, nc)``, in ``precision``."""
    require_program("gcc", "gcc")
    nc = A.shape[1]
    dtype = np.float64 if precision == "double" else np.float32
    body = _adjugate_solve(nc, precision)
    text = SOLVE_MAIN.replace("SOLVE", body).replace("TYPE", precision)
    (tmp_path / "solve.c").write_text(f"#define NC {nc}\n" + text)
    exe = tmp_path / "solve"
    subprocess.run(
        ["gcc", *CFLAGS, "-o", str(exe), str(tmp_path / "solve.c"), "-lm"], check=True, capture_output=True, text=True
    )
    rows = np.concatenate([A.reshape(len(A), -1), v], axis=1).astype(dtype)
    (tmp_path / "in.bin").write_bytes(rows.tobytes())
    subprocess.run([str(exe), str(len(A)), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.frombuffer((tmp_path / "out.bin").read_bytes(), dtype).reshape(rows.shape)
    return out[:, nc * nc :].astype(np.float64)


def _law_matrices(nc: int, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``J J^T + lambda^2 I`` (lambda = 0.01 m, the law's damping) of random 7-joint Jacobians of an arm's size,
    a third of them near a singular posture (a row nearly a combination of the others: cond up to about 1e4, as
    the law meets), and right-hand sides ``k e + w`` of errors up to a metre."""
    J = rng.normal(scale=0.3, size=(n, nc, 7))
    near = rng.random(n) < 1 / 3
    J[near, -1] = J[near, 0] * rng.uniform(-1, 1, (near.sum(), 1)) + rng.normal(scale=1e-3, size=(near.sum(), 7))
    A = J @ np.swapaxes(J, 1, 2) + 1e-4 * np.eye(nc)
    v = rng.normal(size=(n, nc)) * rng.choice([1e-3, 0.1, 10.0], size=(n, 1))
    return A, v


@pytest.mark.parametrize("nc", [2, 3])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_closed_form_solve_is_lapacks_to_its_conditioning(nc, precision, tmp_path):
    """adj(A) v / det(A) against numpy.linalg.solve: within ``4 eps kappa(A) |y|`` per case (the forward error of a
    backward-stable solve, which LAPACK's is; the cofactors' cancellations stay within it at these sizes), on
    matrices of the law's kind up to a condition number of about 1e4, and the badly conditioned ones reached."""
    rng = np.random.default_rng(nc)
    A, v = _law_matrices(nc, 4000, rng)
    y = _c_solve(A, v, precision, tmp_path)
    # the reference from the same rounded inputs the C read
    dtype = np.float64 if precision == "double" else np.float32
    Ar, vr = A.astype(dtype).astype(np.float64), v.astype(dtype).astype(np.float64)
    ref = np.linalg.solve(Ar, vr[..., None])[..., 0]
    eps = float(np.finfo(dtype).eps)
    kappa = np.linalg.cond(Ar)
    assert kappa.max() > 1e3  # the near-singular postures are there
    err = np.abs(y - ref).max(axis=1)
    bound = 4 * eps * kappa * np.abs(ref).max(axis=1)
    assert np.all(err <= bound), f"worst error over bound {np.max(err / bound):.3g}"
    # and it is not a looser solve than that: typical cases are far inside
    assert np.median(err / bound) < 0.05


def test_closed_form_solve_refuses_other_sizes():
    with pytest.raises(ValueError, match="2 or 3 task coordinates"):
        _adjugate_solve(4, "double")


def test_fixed_rotations_lose_their_rounding_only():
    """_fixed: rotation entries within ROUND_TO_AXIS of 0 or +-1 become exact; the rest, and the translation, stay."""
    c = np.cos(np.pi / 2)  # 6e-17
    T = np.array([[1.0, 0.0, 0.0, 1e-17], [0.0, c, -1.0 + 1e-16, 0.3], [0.0, 1.0, c, 0.0], [0, 0, 0, 1]])
    T[0, 1] = 0.25881904510252074
    out = _fixed(T)
    assert out[1, 1] == 0.0 and out[2, 2] == 0.0 and out[1, 2] == -1.0 and out[2, 1] == 1.0
    assert out[0, 1] == T[0, 1] and out[0, 3] == 1e-17 and out[1, 3] == 0.3  # not a rotation's rounding: kept
    assert np.abs(out - T).max() <= ROUND_TO_AXIS
    assert T[1, 1] == c  # the caller's array is not changed


@pytest.mark.parametrize("config", ["icub_joint", "panda_joint"])
def test_written_out_walk_has_no_rounding_residues(config):
    """The iCub's DH table (its base) and the Panda's URDF carry cos(pi/2) = 6e-17 in their fixed rotations: the walk written
    out has no literal that small left (each would be a product), and no c + (1 - c) diagonal of a joint's
    rotation about its coordinate axis."""
    arm = arm_for(load_config(ROOT / "configs" / f"{config}.toml"))
    ch = arm.chain
    residues = np.abs(np.stack([ch.base, *ch.origins, ch.tool])[:, :3, :3])
    assert np.any((residues > 0) & (residues < ROUND_TO_AXIS))  # the tables do hold them
    src = chain_jacobian_source(arm, "k", "double")
    literals = [float(v) for v in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)", src)]
    assert literals and min(abs(v) for v in literals if v != 0.0) > 1e-12
    assert not re.search(r"c(\d+) \+ v\1\b", src)
