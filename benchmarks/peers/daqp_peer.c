/* DAQP (dual active-set QP, Arnstrom, Bemporad, Axehill, IEEE TAC 2022) on the condensed MPC problem:
 *   min 0.5 U'HU + (F x)'U  s.t.  -U_max <= U <= U_max  (simple bounds).
 * Set up once; each call rewrites f = F x, updates the LDP's linear term and solves from the working set the
 * previous call ended with (DAQP keeps it in its workspace: the warm start). */
#include <stdlib.h>

#include "api.h"
#include "peer_data.h"

static c_float H[PEER_NU * PEER_NU], f[PEER_NU], lb[PEER_NU], ub[PEER_NU], sol[PEER_NU], lam[PEER_NU];
static DAQPProblem qp;
static DAQPWorkspace *work;
static DAQPResult res;

int daqp_peer_init(void)
{
    int i;
    for (i = 0; i < PEER_NU * PEER_NU; ++i) H[i] = PEER_H[i];
    for (i = 0; i < PEER_NU; ++i) {
        f[i] = 0.0;
        ub[i] = PEER_U_MAX;
        lb[i] = -PEER_U_MAX;
    }
    qp.n = PEER_NU;
    qp.m = PEER_NU;
    qp.ms = PEER_NU;
    qp.H = H;
    qp.f = f;
    qp.A = NULL;
    qp.bupper = ub;
    qp.blower = lb;
    qp.sense = NULL;
    qp.break_points = NULL;
    qp.nh = 0;
    qp.problem_type = 0;
    work = calloc(1, sizeof *work);
    if (!work) return -1;
    res.x = sol;
    res.lam = lam;
    return setup_daqp(&qp, work, NULL) < 0 ? -1 : 0;
}

int daqp_peer_control(const double *x, double *u)
{
    int i, j;
    for (i = 0; i < PEER_NU; ++i) {
        double a = 0.0;
        for (j = 0; j < PEER_N; ++j) a += PEER_F[i * PEER_N + j] * x[j];
        f[i] = a;
    }
    if (daqp_update_ldp(DAQP_UPDATE_v, work, &qp) < 0) return -1;
    daqp_solve(&res, work);
    for (j = 0; j < PEER_M; ++j) u[j] = sol[j];
    return res.exitflag > 0 ? res.iter : -1;
}
