/* MPC QP through QOCO's C library: one solver per contact schedule ("slot"), set up once (this is
 * where QOCO allocates), then new values per step and a solve. See qpb_mpc.h. */
#include <stdlib.h>
#include <time.h>
#include "qoco.h"
#include "qpb_mpc.h"

#define QPB_SLOTS 64

typedef struct {
  QOCOSolver* solver;
  int n, m, p, p_nnz, a_nnz, g_nnz;
  QOCOFloat *px, *c, *ax, *b, *gx, *h;
} qpb_slot;

static qpb_slot qpb_slots[QPB_SLOTS];

static double qpb_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static QOCOFloat* qpb_vec(const double* src, int n) {
  QOCOFloat* dst = (QOCOFloat*)malloc(sizeof(QOCOFloat) * (size_t)(n > 0 ? n : 1));
  for (int i = 0; i < n; i++) dst[i] = (QOCOFloat)src[i];
  return dst;
}

static QOCOInt* qpb_ivec(const int* src, int n) {
  QOCOInt* dst = (QOCOInt*)malloc(sizeof(QOCOInt) * (size_t)(n > 0 ? n : 1));
  for (int i = 0; i < n; i++) dst[i] = (QOCOInt)src[i];
  return dst;
}

static void qpb_copy(QOCOFloat* dst, const double* src, int n) {
  for (int i = 0; i < n; i++) dst[i] = (QOCOFloat)src[i];
}

int qpb_float_bytes(void) { return (int)sizeof(QOCOFloat); }

int qpb_qoco_setup(int slot, int n, int m, int p,
                   int p_nnz, const double* p_x, const int* p_i, const int* p_p, const double* c,
                   int a_nnz, const double* a_x, const int* a_i, const int* a_p, const double* b,
                   int g_nnz, const double* g_x, const int* g_i, const int* g_p, const double* h,
                   double eps_abs, double eps_rel, int max_iter) {
  if (slot < 0 || slot >= QPB_SLOTS) return -1;
  qpb_slot* s = &qpb_slots[slot];
  if (s->solver) {  /* a slot set up again (new caller state): release the old solver first */
    qoco_cleanup(s->solver);
    free(s->px); free(s->c); free(s->ax); free(s->b); free(s->gx); free(s->h);
    s->solver = NULL;
  }
  QOCOCscMatrix* P = (QOCOCscMatrix*)malloc(sizeof(QOCOCscMatrix));
  QOCOCscMatrix* A = p ? (QOCOCscMatrix*)malloc(sizeof(QOCOCscMatrix)) : NULL;
  QOCOCscMatrix* G = (QOCOCscMatrix*)malloc(sizeof(QOCOCscMatrix));
  qoco_set_csc(P, n, n, p_nnz, qpb_vec(p_x, p_nnz), qpb_ivec(p_p, n + 1), qpb_ivec(p_i, p_nnz));
  if (A) qoco_set_csc(A, p, n, a_nnz, qpb_vec(a_x, a_nnz), qpb_ivec(a_p, n + 1), qpb_ivec(a_i, a_nnz));
  qoco_set_csc(G, m, n, g_nnz, qpb_vec(g_x, g_nnz), qpb_ivec(g_p, n + 1), qpb_ivec(g_i, g_nnz));
  QOCOSettings* settings = (QOCOSettings*)malloc(sizeof(QOCOSettings));
  set_default_settings(settings);
  settings->verbose = 0;
  settings->abstol = (QOCOFloat)eps_abs;
  settings->reltol = (QOCOFloat)eps_rel;
  settings->max_iters = max_iter;
  s->solver = (QOCOSolver*)malloc(sizeof(QOCOSolver));
  s->n = n; s->m = m; s->p = p; s->p_nnz = p_nnz; s->a_nnz = a_nnz; s->g_nnz = g_nnz;
  s->px = qpb_vec(p_x, p_nnz); s->c = qpb_vec(c, n); s->ax = qpb_vec(a_x, a_nnz); s->b = qpb_vec(b, p);
  s->gx = qpb_vec(g_x, g_nnz); s->h = qpb_vec(h, m);
  QOCOInt rc = qoco_setup(s->solver, n, m, p, P, s->c, A, p ? s->b : NULL, G, s->h, m, 0, NULL, settings);
  if (rc) { free(s->solver); s->solver = NULL; }
  return (int)rc;
}

int qpb_qoco_update(int slot, const double* p_x, const double* c, const double* a_x, const double* b,
                    const double* g_x, const double* h) {
  if (slot < 0 || slot >= QPB_SLOTS || !qpb_slots[slot].solver) return -1;
  qpb_slot* s = &qpb_slots[slot];
  qpb_copy(s->px, p_x, s->p_nnz); qpb_copy(s->c, c, s->n); qpb_copy(s->ax, a_x, s->a_nnz);
  qpb_copy(s->b, b, s->p); qpb_copy(s->gx, g_x, s->g_nnz); qpb_copy(s->h, h, s->m);
  update_vector_data(s->solver, s->c, s->p ? s->b : NULL, s->h);
  update_matrix_data(s->solver, s->px, s->p ? s->ax : NULL, s->gx);
  return 0;
}

int qpb_qoco_solve(int slot, double* x, double* y, double* z, double* solve_s, int* iterations) {
  if (slot < 0 || slot >= QPB_SLOTS || !qpb_slots[slot].solver) return -1;
  qpb_slot* s = &qpb_slots[slot];
  double t0 = qpb_now();
  QOCOInt status = qoco_solve(s->solver);
  *solve_s = qpb_now() - t0;
  for (int i = 0; i < s->n; i++) x[i] = (double)s->solver->sol->x[i];
  for (int i = 0; i < s->p; i++) y[i] = (double)s->solver->sol->y[i];
  for (int i = 0; i < s->m; i++) z[i] = (double)s->solver->sol->z[i];
  *iterations = (int)s->solver->sol->iters;
  return (int)status;
}
