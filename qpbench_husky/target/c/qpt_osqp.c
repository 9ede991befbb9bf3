/* OSQP driver of the target firmware: OSQP's generated code (embedded mode 2) on the fixed-size
 * masked MPC structure, all memory static. dims: n, m, P nnz, C nnz (must equal the generated
 * sizes). Payload (OSQPFloat): P_x, q, C_x, l, u; per QP: vectors and matrix values updated
 * (matrices refactored; the phase mark), then solved. Answer: x (n), y (m). */
#include "osqp.h"
#include "qpb_workspace.h"
#include "qpb_dims.h"
#include "qpt_fw.h"

const char *const qpt_solver_name = "osqp";
static int qpt_configured;

int qpt_driver_solve(const qpt_header *h, void *payload, const qpt_settings *s, qpt_result *r) {
    if (h->dims[0] != QPB_N || h->dims[1] != QPB_M || h->dims[2] != QPB_P_NNZ || h->dims[3] != QPB_C_NNZ) return 1;
    if (!qpt_configured) {
        OSQPSettings st = *qpb_solver.settings;
        if (s->has_eps) { st.eps_abs = s->eps_abs; st.eps_rel = s->eps_rel; }
        if (s->max_iter > 0) st.max_iter = s->max_iter;
        st.warm_starting = 0;
        if (osqp_update_settings(&qpb_solver, &st)) return 2;
        qpt_configured = 1;
    }
    OSQPFloat *p = payload;
    OSQPFloat *px = p; p += QPB_P_NNZ;
    OSQPFloat *q = p; p += QPB_N;
    OSQPFloat *cx = p; p += QPB_C_NNZ;
    OSQPFloat *l = p; p += QPB_M;
    OSQPFloat *u = p;
    if (osqp_update_data_vec(&qpb_solver, q, l, u)) return 2;
    if (osqp_update_data_mat(&qpb_solver, px, OSQP_NULL, QPB_P_NNZ, cx, OSQP_NULL, QPB_C_NNZ)) return 2;
    qpt_mark_phase(); /* set-up: data updated, KKT matrix refactorised */
    osqp_solve(&qpb_solver);
    r->x = qpb_solver.solution->x; r->nx = QPB_N;
    r->y = qpb_solver.solution->y; r->ny = QPB_M;
    r->status = (int)qpb_solver.info->status_val;
    r->solved = r->status == 1 || r->status == 2;
    r->iterations = (int)qpb_solver.info->iter;
    return 0;
}
