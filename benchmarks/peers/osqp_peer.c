/* OSQP (ADMM, Stellato et al., Math. Prog. Comp. 2020) from its code generator, on the condensed MPC problem
 *   min 0.5 U'HU + (F x)'U  s.t.  -U_max <= U <= U_max.
 * H and the box live in the generated workspace; each call writes q = F x and solves, warm-started from the
 * previous primal and dual solution (the generated settings keep warm starting on). ADMM meets the box only
 * to its tolerance: the command is clipped to it, as a deployed controller would. */
#include "osqp.h"
#include "peer_data.h"
#include "peer_osqp_workspace.h"

int osqp_peer_init(void) { return 0; }

int osqp_peer_control(const double *x, double *u)
{
    OSQPFloat q[PEER_NU];
    int i, j;
    for (i = 0; i < PEER_NU; ++i) {
        double a = 0.0;
        for (j = 0; j < PEER_N; ++j) a += PEER_F[i * PEER_N + j] * x[j];
        q[i] = a;
    }
    if (osqp_update_data_vec(&peer_osqp_solver, q, OSQP_NULL, OSQP_NULL)) return -1;
    osqp_solve(&peer_osqp_solver);
    for (j = 0; j < PEER_M; ++j) {
        double v = peer_osqp_solver.solution->x[j];
        u[j] = v > PEER_U_MAX ? PEER_U_MAX : (v < -PEER_U_MAX ? -PEER_U_MAX : v);
    }
    return peer_osqp_solver.info->status_val == OSQP_SOLVED ? (int)peer_osqp_solver.info->iter : -1;
}
