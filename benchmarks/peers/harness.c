/* Times the embedded MPC peers and the generated mu_0 per control step, interleaved in one process.
 *
 *   harness R STATES N OUT
 *
 * reads N states (N x PEER_N doubles) from STATES and, R times over, calls every controller once per state in
 * order (consecutive states are consecutive control steps, so a solver's warm start is the previous step's
 * solution), timing each call with CLOCK_MONOTONIC. Writes to OUT, per controller: the first command of each
 * state (N x PEER_M doubles, first pass), the iterations or -1 on failure (N ints) and the call times in ns
 * (R x N doubles). Prints the controllers' names (and TinyMPC's terminal weight) as one JSON line. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "peer_data.h"

typedef int (*control_fn)(const double *x, double *u);

#ifdef PEER_MU0
#include "rhnc_mu0.h"
static int mu0_control(const double *x, double *u) { return rhnc_mu0_control(x, u) ? -1 : 0; }
#endif
#ifdef PEER_DAQP
int daqp_peer_init(void);
int daqp_peer_control(const double *x, double *u);
#endif
#ifdef PEER_OSQP
int osqp_peer_init(void);
int osqp_peer_control(const double *x, double *u);
#endif
#ifdef PEER_TINYMPC
int tinympc_peer_init(void);
int tinympc_peer_control(const double *x, double *u);
void tinympc_peer_terminal(double *P);
#endif

/* The timer alone: what every timed call includes besides the controller */
static int empty_control(const double *x, double *u) { (void)x; (void)u; return 0; }

static const struct { const char *name; control_fn fn; } CONTROLLERS[] = {
    {"timer", empty_control},
#ifdef PEER_MU0
    {"mu0", mu0_control},
#endif
#ifdef PEER_DAQP
    {"daqp", daqp_peer_control},
#endif
#ifdef PEER_OSQP
    {"osqp", osqp_peer_control},
#endif
#ifdef PEER_TINYMPC
    {"tinympc", tinympc_peer_control},
#endif
};
#define NC ((int)(sizeof CONTROLLERS / sizeof CONTROLLERS[0]))

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }

int main(int argc, char **argv)
{
    int R, N, r, k, c, j;
    double *xs, *us, *times, u[PEER_M];
    int *iters;
    FILE *f;
    if (argc != 5) return 2;
    R = atoi(argv[1]);
    N = atoi(argv[3]);
    xs = malloc((size_t)N * PEER_N * sizeof *xs);
    us = malloc((size_t)NC * N * PEER_M * sizeof *us);
    iters = malloc((size_t)NC * N * sizeof *iters);
    times = malloc((size_t)NC * R * N * sizeof *times);
    if (!xs || !us || !iters || !times || R < 1 || N < 1) return 3;
    f = fopen(argv[2], "rb");
    if (!f || fread(xs, sizeof *xs, (size_t)N * PEER_N, f) != (size_t)N * PEER_N) return 4;
    fclose(f);
#ifdef PEER_DAQP
    if (daqp_peer_init()) return 5;
#endif
#ifdef PEER_OSQP
    if (osqp_peer_init()) return 5;
#endif
#ifdef PEER_TINYMPC
    if (tinympc_peer_init()) return 5;
#endif
    for (r = 0; r < R; ++r) {
        for (c = 0; c < NC; ++c) {
            for (k = 0; k < N; ++k) {
                double t0 = now();
                int it = CONTROLLERS[c].fn(xs + (size_t)k * PEER_N, u);
                times[((size_t)c * R + r) * N + k] = now() - t0;
                if (r == 0) {
                    iters[(size_t)c * N + k] = it;
                    for (j = 0; j < PEER_M; ++j) us[((size_t)c * N + k) * PEER_M + j] = u[j];
                }
            }
        }
    }
    f = fopen(argv[4], "wb");
    if (!f) return 6;
    for (c = 0; c < NC; ++c) {
        fwrite(us + (size_t)c * N * PEER_M, sizeof *us, (size_t)N * PEER_M, f);
        fwrite(iters + (size_t)c * N, sizeof *iters, (size_t)N, f);
        fwrite(times + (size_t)c * R * N, sizeof *times, (size_t)R * N, f);
    }
    fclose(f);
    printf("{\"controllers\": [");
    for (c = 0; c < NC; ++c) printf("%s\"%s\"", c ? ", " : "", CONTROLLERS[c].name);
    printf("]");
#ifdef PEER_TINYMPC
    {
        double P[PEER_N * PEER_N];
        tinympc_peer_terminal(P);
        printf(", \"tinympc_terminal\": [");
        for (j = 0; j < PEER_N * PEER_N; ++j) printf("%s%.17g", j ? ", " : "", P[j]);
        printf("]");
    }
#endif
    printf("}\n");
    return 0;
}
