/* The replay loop of the target firmware (see qpt_fw.h). One output line per frame:
 *
 *   QPT1 hello solver=NAME real=4|8 counter=ticks|cycles|none
 *   QPT1 r seq=N status=S solved=0|1 iter=K heap=B stack=B allocs=A counter=C x=HEX y=HEX z=HEX
 *   QPT1 error seq=N what=WORD
 *
 * HEX is the little-endian bytes of the qpt_real array, two hex digits a byte (empty: none).
 * counter is the SysTick ticks (emulator, counting down: a delta) or DWT cycles (board) spent
 * between the markers, "-" where the platform has none. No printf: formatting by hand keeps
 * the image free of floating-point formatting (and so of double-precision code). */
#include <string.h>
#include "qpt_fw.h"

#ifndef QPT_IO_BYTES
#define QPT_IO_BYTES (1024u * 1024u)
#endif

/* The frame payload (the QP the controller would hold): its own section, not solver RAM. */
static uint64_t qpt_io[QPT_IO_BYTES / 8] __attribute__((section(".qpt_io")));
#ifndef QPT_LINE_BYTES
#define QPT_LINE_BYTES (64u * 1024u)
#endif
static char qpt_line[QPT_LINE_BYTES];
static size_t qpt_len;

__attribute__((noinline)) void qpt_mark_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void qpt_mark_end(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void qpt_mark_phase(void) { __asm__ volatile("" ::: "memory"); }

static void put(const char *s) {
    size_t n = strlen(s);
    if (qpt_len + n < sizeof qpt_line) { memcpy(qpt_line + qpt_len, s, n); qpt_len += n; }
}

static void put_u(unsigned long v) {
    char b[24];
    int i = 23;
    b[i] = 0;
    do { b[--i] = (char)('0' + v % 10); v /= 10; } while (v && i > 0);
    put(b + i);
}

static void put_i(long v) {
    if (v < 0) { put("-"); put_u((unsigned long)(-v)); } else put_u((unsigned long)v);
}

static void put_hex(const char *key, const void *data, int count) {
    static const char digits[] = "0123456789abcdef";
    const unsigned char *p = data;
    size_t n = (size_t)(count > 0 ? count : 0) * sizeof(qpt_real);
    put(key);
    if (qpt_len + 2 * n >= sizeof qpt_line) n = 0;
    for (size_t i = 0; i < n; i++) {
        qpt_line[qpt_len++] = digits[p[i] >> 4];
        qpt_line[qpt_len++] = digits[p[i] & 15];
    }
}

static void emit(int out) {
    put("\n");
    if (qpt_write(out, qpt_line, qpt_len)) qpt_exit(3);
    qpt_len = 0;
}

static void error_line(int out, uint32_t seq, const char *what) {
    put("QPT1 error seq="); put_u(seq); put(" what="); put(what); emit(out);
}

int qpt_main(void) {
    char args[512];
    qpt_platform_init();
    if (qpt_args(args, sizeof args)) qpt_exit(2);
    char *space = strchr(args, ' ');
    if (!space) qpt_exit(2);
    *space = 0;
    char *out_path = space + 1;
    char *end = strchr(out_path, ' ');
    if (end) *end = 0;
    int in = qpt_open(args, 0);
    int out = qpt_open(out_path, 1);
    if (in < 0 || out < 0) qpt_exit(2);
    put("QPT1 hello solver="); put(qpt_solver_name); put(" real="); put_u(sizeof(qpt_real));
    put(" counter="); put(qpt_counter_name[0] ? qpt_counter_name : "none"); emit(out);
    /* calibration: the markers back to back, so the host learns their own cost */
    qpt_mark_begin();
    qpt_mark_phase();
    qpt_mark_end();
    qpt_settings settings = {0, 0, 0, 0};
    for (;;) {
        qpt_header h;
        if (qpt_read(in, &h, sizeof h)) qpt_exit(0); /* the host closed the input: done */
        if (h.magic != QPT_FRAME_MAGIC) { error_line(out, h.seq, "magic"); qpt_exit(4); }
        if (h.payload_bytes > sizeof qpt_io) {
            error_line(out, h.seq, "too-large");
            /* skip the payload in chunks so the stream stays in step */
            for (uint32_t left = h.payload_bytes; left; ) {
                uint32_t n = left < sizeof qpt_io ? left : (uint32_t)sizeof qpt_io;
                if (qpt_read(in, qpt_io, n)) qpt_exit(0);
                left -= n;
            }
            continue;
        }
        if (h.payload_bytes && qpt_read(in, qpt_io, h.payload_bytes)) qpt_exit(0);
        if (h.kind == QPT_QUIT) qpt_exit(0);
        if (h.kind == QPT_CONFIG) {
            const qpt_real *v = (const qpt_real *)qpt_io;
            settings.eps_abs = v[0];
            settings.eps_rel = v[1];
            memcpy(&settings.max_iter, (const char *)qpt_io + 2 * sizeof(qpt_real), sizeof(int32_t));
            settings.has_eps = h.dims[0];
            put("QPT1 config seq="); put_u(h.seq); emit(out);
            continue;
        }
        qpt_result r;
        memset(&r, 0, sizeof r);
        qpt_stack_paint();
        qpt_heap_window();
        long calls0 = qpt_heap_calls();
        uint32_t t0 = qpt_counter_now();
        qpt_mark_begin();
        int rc = qpt_driver_solve(&h, qpt_io, &settings, &r);
        qpt_mark_end();
        uint32_t t1 = qpt_counter_now();
        long calls = qpt_heap_calls() - calls0;
        if (rc) { error_line(out, h.seq, rc == 1 ? "dims" : "setup"); continue; }
        put("QPT1 r seq="); put_u(h.seq); put(" status="); put_i(r.status); put(" solved="); put_u(r.solved ? 1 : 0);
        put(" iter="); put_i(r.iterations); put(" heap="); put_u(qpt_heap_peak()); put(" stack="); put_u(qpt_stack_used());
        put(" allocs="); put_i(calls); put(" counter=");
        if (qpt_counter_name[0]) put_u(qpt_counter_delta(t0, t1)); else put("-");
        put_hex(" x=", r.x, r.nx);
        put_hex(" y=", r.y, r.ny);
        put_hex(" z=", r.z, r.nz);
        emit(out);
    }
}
