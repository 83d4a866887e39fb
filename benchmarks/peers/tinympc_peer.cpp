/* TinyMPC (ADMM with a cached infinite-horizon Riccati gain, Nguyen, Schoedel et al., ICRA 2024) on the stage-wise
 * MPC problem, built from the sources of its PyPI distribution. Each call sets x_0 and solves, starting from the
 * slack and dual variables the previous call ended with. TinyMPC's terminal weight is its own cached
 * cost-to-go P_inf (of the problem with Q + rho I, R + rho I), which tinympc_peer_terminal reports. */
#include <iostream>

#include "tiny_api.hpp"

extern "C" {
#include "peer_data.h"
int tinympc_peer_init(void);
int tinympc_peer_control(const double *x, double *u);
void tinympc_peer_terminal(double *P);
}

static TinySolver *solver;

int tinympc_peer_init(void)
{
    tinyMatrix A(PEER_N, PEER_N), B(PEER_N, PEER_M), Q = tinyMatrix::Zero(PEER_N, PEER_N);
    tinyMatrix R = tinyMatrix::Zero(PEER_M, PEER_M), fdyn = tinyMatrix::Zero(PEER_N, 1);
    for (int i = 0; i < PEER_N; ++i) {
        for (int j = 0; j < PEER_N; ++j) A(i, j) = PEER_A[i * PEER_N + j];
        for (int j = 0; j < PEER_M; ++j) B(i, j) = PEER_B[i * PEER_M + j];
        Q(i, i) = PEER_TINY_Q[i];
    }
    for (int j = 0; j < PEER_M; ++j) R(j, j) = PEER_TINY_R;
    std::cout.setstate(std::ios_base::badbit);  // the library reports every solve on std::cout: keep that out of the timing
    if (tiny_setup(&solver, A, B, fdyn, Q, R, PEER_TINY_RHO, PEER_N, PEER_M, PEER_T + 1, 0)) return -1;
    tinyMatrix u_min = tinyMatrix::Constant(PEER_M, PEER_T, -PEER_U_MAX);
    tinyMatrix u_max = tinyMatrix::Constant(PEER_M, PEER_T, PEER_U_MAX);
    tinyMatrix x_min = tinyMatrix::Constant(PEER_N, PEER_T + 1, -1e30);
    tinyMatrix x_max = tinyMatrix::Constant(PEER_N, PEER_T + 1, 1e30);
    if (tiny_set_bound_constraints(solver, x_min, x_max, u_min, u_max)) return -1;
    solver->settings->en_state_bound = 0;
    solver->settings->abs_pri_tol = PEER_TINY_TOL;
    solver->settings->abs_dua_tol = PEER_TINY_TOL;
    solver->settings->max_iter = PEER_TINY_MAX_ITER;
    return 0;
}

int tinympc_peer_control(const double *x, double *u)
{
    tinyVector x0(PEER_N);
    for (int i = 0; i < PEER_N; ++i) x0(i) = x[i];
    tiny_set_x0(solver, x0);
    int status = tiny_solve(solver);
    for (int j = 0; j < PEER_M; ++j) u[j] = solver->solution->u(j, 0);
    return status == 0 ? solver->solution->iter : -1;
}

void tinympc_peer_terminal(double *P)
{
    for (int i = 0; i < PEER_N; ++i)
        for (int j = 0; j < PEER_N; ++j) P[i * PEER_N + j] = solver->cache->Pinf(i, j);
}
