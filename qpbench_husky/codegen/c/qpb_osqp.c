/* MPC QP through OSQP's generated code (embedded mode 2: vectors and matrix values updated per step).
 * The structure (sizes, sparsity) is frozen in qpb_workspace.c; see qpb_mpc.h for the call sequence. */
#include <time.h>
#include "osqp.h"
#include "qpb_workspace.h"
#include "qpb_dims.h"
#include "qpb_mpc.h"

static OSQPFloat qpb_px[QPB_P_NNZ], qpb_q[QPB_N], qpb_cx[QPB_C_NNZ], qpb_l[QPB_M], qpb_u[QPB_M], qpb_x0[QPB_N];

static double qpb_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void qpb_copy(OSQPFloat* dst, const double* src, int n) {
  for (int i = 0; i < n; i++) dst[i] = (OSQPFloat)src[i];
}

int qpb_dims(int* n, int* m, int* p_nnz, int* c_nnz) {
  *n = QPB_N; *m = QPB_M; *p_nnz = QPB_P_NNZ; *c_nnz = QPB_C_NNZ;
  return (int)sizeof(OSQPFloat);
}

int qpb_setup(double eps_abs, double eps_rel, int max_iter) {
  OSQPSettings s = *qpb_solver.settings;
  s.eps_abs = (OSQPFloat)eps_abs;
  s.eps_rel = (OSQPFloat)eps_rel;
  s.max_iter = max_iter;
  s.warm_starting = 0;
  return (int)osqp_update_settings(&qpb_solver, &s);
}

int qpb_update(const double* p_x, const double* q, const double* c_x, const double* l, const double* u) {
  qpb_copy(qpb_px, p_x, QPB_P_NNZ); qpb_copy(qpb_q, q, QPB_N); qpb_copy(qpb_cx, c_x, QPB_C_NNZ);
  qpb_copy(qpb_l, l, QPB_M); qpb_copy(qpb_u, u, QPB_M);
  OSQPInt rc = osqp_update_data_vec(&qpb_solver, qpb_q, qpb_l, qpb_u);
  if (rc) return (int)rc;
  return (int)osqp_update_data_mat(&qpb_solver, qpb_px, OSQP_NULL, QPB_P_NNZ, qpb_cx, OSQP_NULL, QPB_C_NNZ);
}

int qpb_warm_start(const double* x) {
  qpb_copy(qpb_x0, x, QPB_N);
  OSQPSettings s = *qpb_solver.settings;
  s.warm_starting = 1;
  osqp_update_settings(&qpb_solver, &s);
  return (int)osqp_warm_start(&qpb_solver, qpb_x0, OSQP_NULL);
}

int qpb_solve(double* x, double* y, double* solve_s, int* iterations) {
  double t0 = qpb_now();
  osqp_solve(&qpb_solver);
  *solve_s = qpb_now() - t0;
  for (int i = 0; i < QPB_N; i++) x[i] = (double)qpb_solver.solution->x[i];
  for (int i = 0; i < QPB_M; i++) y[i] = (double)qpb_solver.solution->y[i];
  *iterations = (int)qpb_solver.info->iter;
  int status = (int)qpb_solver.info->status_val;
  OSQPSettings s = *qpb_solver.settings;
  if (s.warm_starting) { s.warm_starting = 0; osqp_update_settings(&qpb_solver, &s); }
  return status;
}
