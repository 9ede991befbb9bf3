/* qpbench-husky target firmware: replays MPC QPs fed by the host, one frame at a time.
 *
 * Host -> firmware (input handle): frames of a 48-byte header, little-endian,
 *   uint32 magic QPT_FRAME_MAGIC, uint32 kind (QPT_SOLVE, QPT_CONFIG, QPT_QUIT), uint32 seq,
 *   uint32 payload bytes, int32 dims[8] (their meaning is the driver's), then the payload: the
 *   QP in the solver's own form, reals already in the build's float type (qpt_real).
 * Firmware -> host (output handle): text lines, one per frame (format in qpt_main.c), the same on
 * the emulator and on a board.
 *
 * The platform layer (qpt_plat_*.c) gives I/O, a cycle or tick counter and the stack limits; the
 * driver (qpt_<solver>.c) runs one QP. */
#ifndef QPT_FW_H
#define QPT_FW_H
#include <stddef.h>
#include <stdint.h>

#ifdef QPT_SINGLE
typedef float qpt_real;
#else
typedef double qpt_real;
#endif

#define QPT_FRAME_MAGIC 0x31545051u /* "QPT1" */
enum { QPT_SOLVE = 1, QPT_CONFIG = 2, QPT_QUIT = 3 };

typedef struct {
    uint32_t magic, kind, seq, payload_bytes;
    int32_t dims[8];
} qpt_header;

/* Settings of a QPT_CONFIG frame (payload: qpt_real eps_abs, eps_rel; then int32 max_iter). */
typedef struct {
    qpt_real eps_abs, eps_rel;
    int32_t max_iter;
    int32_t has_eps; /* 0: the solver's own defaults */
} qpt_settings;

/* What a driver returns for one QP: solution vectors in the solver's layout (x, then the
 * multipliers y and z, either may be empty) and its own status and iteration count. */
typedef struct {
    const qpt_real *x, *y, *z;
    int nx, ny, nz;
    int status;     /* solver's status value */
    int solved;     /* 1 if the solver reports a solution */
    int iterations;
} qpt_result;

/* driver (one per solver build) */
extern const char *const qpt_solver_name;
int qpt_driver_solve(const qpt_header *h, void *payload, const qpt_settings *s, qpt_result *r);

/* platform */
void qpt_platform_init(void);
int qpt_open(const char *path, int write);             /* handle, < 0 on failure */
int qpt_read(int handle, void *buf, size_t n);         /* 0 once all n bytes are read */
int qpt_write(int handle, const void *buf, size_t n);  /* 0 once all n bytes are written */
int qpt_args(char *buf, size_t n);                     /* "IN OUT" paths, 0 on success */
void qpt_exit(int code) __attribute__((noreturn));
uint32_t qpt_counter_now(void);                        /* SysTick (counts down) or cycles (up) */
uint32_t qpt_counter_delta(uint32_t t0, uint32_t t1);
extern const char *const qpt_counter_name;             /* "ticks", "cycles" or "" (none) */
void qpt_stack_paint(void);                            /* paint the unused stack below here */
size_t qpt_stack_used(void);                           /* bytes used below the painted point */

/* heap accounting (qpt_heap.c) */
void qpt_heap_window(void);      /* start of a QP: peak := live */
size_t qpt_heap_peak(void);      /* peak live bytes since the window opened */
long qpt_heap_calls(void);       /* heap calls so far */

/* the markers the counting plugin watches: never inlined, each starts its own block. A driver
 * calls qpt_mark_phase() once, between its set-up part (data copied in, matrices factorised or
 * the problem transformed) and its solve: the plugin reports the count up to there apart. */
void qpt_mark_begin(void);
void qpt_mark_end(void);
void qpt_mark_phase(void);
#endif
