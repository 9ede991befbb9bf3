/* QOCO driver of the target firmware: one QOCO solver at a time. A QP whose sizes and sparsity
 * patterns equal the current solver's updates it in place; any other (a new contact schedule)
 * releases it and sets a new one up (QOCO allocates there). dims: n, m (rows of G), p (rows of
 * A), P nnz, A nnz, G nnz. Payload, each array padded to 8 bytes: P_x, P_i, P_p, c, A_x, A_i,
 * A_p, b, G_x, G_i, G_p, h (indices int32, values qpt_real). Answer: x (n), y (p), z (m). */
#include <stdlib.h>
#include <string.h>
#include "qoco.h"
#include "qpt_fw.h"
#include "timer.h"

const char *const qpt_solver_name = "qoco";

/* QOCO times its phases; the firmware has no wall clock (the plugin counts): no-op timers. */
void start_timer(QOCOTimer *t) { (void)t; }
void stop_timer(QOCOTimer *t) { (void)t; }
QOCOFloat get_elapsed_time_sec(QOCOTimer *t) { (void)t; return 0; }

typedef struct {
    QOCOSolver *solver;
    int n, m, p, pn, an, gn;
    int32_t *pattern; /* P_i, P_p, A_i, A_p, G_i, G_p of the set-up QP */
    size_t pattern_len;
    QOCOFloat *px, *c, *ax, *b, *gx, *h; /* QOCO keeps pointers to these */
} qpt_qoco;

static qpt_qoco cur;

static void *take(char **p, size_t bytes) {
    void *at = *p;
    *p += (bytes + 7u) & ~(size_t)7u;
    return at;
}

static QOCOFloat *keep(const qpt_real *src, int n) {
    QOCOFloat *d = malloc(sizeof(QOCOFloat) * (size_t)(n > 0 ? n : 1));
    for (int i = 0; i < n; i++) d[i] = (QOCOFloat)src[i];
    return d;
}

static QOCOInt *keep_int(const int32_t *src, int n) {
    QOCOInt *d = malloc(sizeof(QOCOInt) * (size_t)(n > 0 ? n : 1));
    for (int i = 0; i < n; i++) d[i] = (QOCOInt)src[i];
    return d;
}

static void release(void) {
    if (!cur.solver) return;
    qoco_cleanup(cur.solver);
    free(cur.pattern); free(cur.px); free(cur.c); free(cur.ax); free(cur.b); free(cur.gx); free(cur.h);
    memset(&cur, 0, sizeof cur);
}

static void copy_into(QOCOFloat *dst, const qpt_real *src, int n) {
    for (int i = 0; i < n; i++) dst[i] = (QOCOFloat)src[i];
}

int qpt_driver_solve(const qpt_header *hd, void *payload, const qpt_settings *s, qpt_result *r) {
    int n = hd->dims[0], m = hd->dims[1], p = hd->dims[2], pn = hd->dims[3], an = hd->dims[4], gn = hd->dims[5];
    if (n <= 0 || m < 0 || p < 0 || pn < 0 || an < 0 || gn < 0) return 1;
    char *at = payload;
    qpt_real *px = take(&at, sizeof(qpt_real) * (size_t)pn);
    int32_t *pi = take(&at, 4u * (size_t)pn), *pp = take(&at, 4u * (size_t)(n + 1));
    qpt_real *c = take(&at, sizeof(qpt_real) * (size_t)n);
    qpt_real *ax = take(&at, sizeof(qpt_real) * (size_t)an);
    int32_t *ai = take(&at, 4u * (size_t)an), *ap = take(&at, 4u * (size_t)(n + 1));
    qpt_real *b = take(&at, sizeof(qpt_real) * (size_t)p);
    qpt_real *gx = take(&at, sizeof(qpt_real) * (size_t)gn);
    int32_t *gi = take(&at, 4u * (size_t)gn), *gp = take(&at, 4u * (size_t)(n + 1));
    qpt_real *h = take(&at, sizeof(qpt_real) * (size_t)m);
    size_t plen = (size_t)pn + (size_t)an + (size_t)gn + 3u * (size_t)(n + 1);
    int same = cur.solver && cur.n == n && cur.m == m && cur.p == p && cur.pn == pn && cur.an == an && cur.gn == gn;
    if (same) {
        const int32_t *parts[6] = {pi, pp, ai, ap, gi, gp};
        size_t lens[6] = {(size_t)pn, (size_t)n + 1, (size_t)an, (size_t)n + 1, (size_t)gn, (size_t)n + 1};
        size_t off = 0;
        for (int k = 0; k < 6 && same; k++) {
            same = memcmp(cur.pattern + off, parts[k], 4u * lens[k]) == 0;
            off += lens[k];
        }
    }
    if (!same) {
        release();
        cur.n = n; cur.m = m; cur.p = p; cur.pn = pn; cur.an = an; cur.gn = gn;
        cur.pattern_len = plen;
        cur.pattern = malloc(4u * plen);
        size_t off = 0;
        memcpy(cur.pattern + off, pi, 4u * (size_t)pn); off += (size_t)pn;
        memcpy(cur.pattern + off, pp, 4u * (size_t)(n + 1)); off += (size_t)n + 1;
        memcpy(cur.pattern + off, ai, 4u * (size_t)an); off += (size_t)an;
        memcpy(cur.pattern + off, ap, 4u * (size_t)(n + 1)); off += (size_t)n + 1;
        memcpy(cur.pattern + off, gi, 4u * (size_t)gn); off += (size_t)gn;
        memcpy(cur.pattern + off, gp, 4u * (size_t)(n + 1));
        QOCOCscMatrix *P = malloc(sizeof *P), *A = p ? malloc(sizeof *A) : NULL, *G = malloc(sizeof *G);
        qoco_set_csc(P, n, n, pn, keep(px, pn), keep_int(pp, n + 1), keep_int(pi, pn));
        if (A) qoco_set_csc(A, p, n, an, keep(ax, an), keep_int(ap, n + 1), keep_int(ai, an));
        qoco_set_csc(G, m, n, gn, keep(gx, gn), keep_int(gp, n + 1), keep_int(gi, gn));
        QOCOSettings *st = malloc(sizeof *st);
        set_default_settings(st);
        st->verbose = 0;
        if (s->has_eps) { st->abstol = s->eps_abs; st->reltol = s->eps_rel; }
        if (s->max_iter > 0) st->max_iters = s->max_iter;
        cur.px = keep(px, pn); cur.c = keep(c, n); cur.ax = keep(ax, an); cur.b = keep(b, p);
        cur.gx = keep(gx, gn); cur.h = keep(h, m);
        cur.solver = malloc(sizeof(QOCOSolver));
        if (qoco_setup(cur.solver, n, m, p, P, cur.c, A, p ? cur.b : NULL, G, cur.h, m, 0, NULL, st)) {
            free(cur.solver);
            cur.solver = NULL;
            return 2;
        }
    } else {
        copy_into(cur.px, px, pn); copy_into(cur.c, c, n); copy_into(cur.ax, ax, an); copy_into(cur.b, b, p);
        copy_into(cur.gx, gx, gn); copy_into(cur.h, h, m);
        update_vector_data(cur.solver, cur.c, p ? cur.b : NULL, cur.h);
        update_matrix_data(cur.solver, cur.px, p ? cur.ax : NULL, cur.gx);
    }
    qpt_mark_phase(); /* set-up (a new schedule) or update done; QOCO factorises in every iteration */
    int status = (int)qoco_solve(cur.solver);
    r->x = (const qpt_real *)cur.solver->sol->x; r->nx = n;
    r->y = (const qpt_real *)cur.solver->sol->y; r->ny = p;
    r->z = (const qpt_real *)cur.solver->sol->z; r->nz = m;
    r->status = status;
    r->solved = status == 1 || status == 2;
    r->iterations = (int)cur.solver->sol->iters;
    return 0;
}
