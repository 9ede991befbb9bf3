/* DAQP driver of the target firmware: each QP is set up and solved as daqp_quadprog does it (the
 * LDP of H and A is formed anew, since both change every MPC step; the workspace is allocated and
 * freed inside the call), with the phase mark between the set-up (the Cholesky factor of H and
 * M = A R^-1) and the solve. dims: n, m (simple bounds + rows), ms (simple bounds). Payload, qpt_real
 * unless said: H (n x n, row-major), f (n), A ((m - ms) x n), bupper (m), blower (m),
 * sense (m int32). Answer: x (n), and the multipliers lam (m) as z. */
#include "api.h"
#include "qpt_fw.h"

#ifndef QPT_MAX_N
#define QPT_MAX_N 512
#endif
#ifndef QPT_MAX_M
#define QPT_MAX_M 1024
#endif

const char *const qpt_solver_name = "daqp";
static c_float qpt_x[QPT_MAX_N], qpt_lam[QPT_MAX_M];

int qpt_driver_solve(const qpt_header *h, void *payload, const qpt_settings *s, qpt_result *r) {
    int n = h->dims[0], m = h->dims[1], ms = h->dims[2];
    if (n <= 0 || n > QPT_MAX_N || m < ms || m > QPT_MAX_M || ms < 0) return 1;
    c_float *p = payload;
    DAQPProblem qp = {0};
    qp.n = n; qp.m = m; qp.ms = ms;
    qp.H = p; p += (size_t)n * n;
    qp.f = p; p += n;
    qp.A = p; p += (size_t)(m - ms) * n;
    qp.bupper = p; p += m;
    qp.blower = p; p += m;
    qp.sense = (int *)p;
    DAQPSettings settings;
    daqp_default_settings(&settings);
    if (s->has_eps) { settings.primal_tol = s->eps_abs; settings.dual_tol = s->eps_abs; }
    if (s->max_iter > 0) settings.iter_limit = s->max_iter;
    DAQPResult res;
    res.x = qpt_x;
    res.lam = qpt_lam;
    /* daqp_quadprog's body (api.c), the phase mark added */
    DAQPWorkspace work;
    work.settings = &settings;
    int setup_flag = setup_daqp_main(&qp, &work, &res.setup_time, DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate);
    res.exitflag = setup_flag;
    qpt_mark_phase();
    if (setup_flag >= 0) {
        daqp_solve(&res, &work);
        work.settings = NULL;
        free_daqp_workspace(&work);
        free_daqp_ldp(&work);
    } else {
        res.iter = 0;
    }
    r->x = qpt_x; r->nx = n;
    r->z = qpt_lam; r->nz = m;
    r->status = res.exitflag;
    r->solved = res.exitflag > 0;
    r->iterations = res.iter;
    return 0;
}
