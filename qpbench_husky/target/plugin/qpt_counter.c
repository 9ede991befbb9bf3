/* qpt_counter: exact instruction count and instruction-class mix between two marker functions,
 * for qpbench-husky's emulated targets (QEMU TCG plugin, API version 1).
 *
 * Arguments: begin=0xADDR, end=0xADDR, phase=0xADDR (entry addresses of the firmware's
 * qpt_mark_begin, qpt_mark_end and qpt_mark_phase; a Thumb bit is dropped; phase is optional),
 * isa=thumb|a64, out=PATH (a file or FIFO, opened for writing). Every time the end marker runs, one
 * record of QPT_RECORD_WORDS little-endian uint64 is written to PATH: a magic word, the
 * instructions executed since the last begin marker, one count per class of qpt_class (plus
 * QPT_MULTI_REGS, the registers moved by load/store-multiple instructions, for cycle models that
 * charge 1 + N), then the same QPT_N_COUNTERS + 1 words counted from the begin marker to the last
 * phase marker before the end (zeros when none ran): a driver's set-up part.
 *
 * How: at translation each instruction is classified once from its disassembly and the block gets
 * a slot holding its class counts; the block then carries a single inline add (its slot's
 * execution count), so counting costs one add per executed block. The begin marker zeroes the
 * execution counts; the phase and end markers sum execution count x class counts over the slots.
 * The count is exact while blocks run to their end, which holds between the markers (no interrupts
 * or faults in a solve). */
#include "qpt_plugin_api.h"
#include <ctype.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

QEMU_PLUGIN_EXPORT int qemu_plugin_version = 1;

enum qpt_class {
    QPT_ALU, QPT_MUL, QPT_DIV, QPT_LOAD, QPT_STORE, QPT_LOAD_MULTI, QPT_STORE_MULTI, QPT_BRANCH,
    QPT_FP_LOAD, QPT_FP_STORE, QPT_FP_LOAD_MULTI, QPT_FP_STORE_MULTI,
    QPT_FP_ADDMUL_F32, QPT_FP_ADDMUL_F64, QPT_FP_MAC_F32, QPT_FP_MAC_F64,
    QPT_FP_DIVSQRT_F32, QPT_FP_DIVSQRT_F64, QPT_FP_OTHER, QPT_N_CLASSES
};
#define QPT_MULTI_REGS QPT_N_CLASSES           /* extra counter after the classes */
#define QPT_N_COUNTERS (QPT_N_CLASSES + 1)
#define QPT_BLOCK_WORDS (1 + QPT_N_COUNTERS)   /* instructions, then the counters */
#define QPT_RECORD_WORDS (1 + 2 * QPT_BLOCK_WORDS)
#define QPT_MAGIC 0x3154504351ull              /* "QCPT1" */

/* One translated block: how often it ran since the begin marker, and what it holds. Only the
 * counters present are stored (a block has a few classes). */
typedef struct {
    uint64_t execs;
    uint32_t n_insns;
    uint8_t n_kinds;
    uint8_t kind[QPT_N_COUNTERS];
    uint32_t count[QPT_N_COUNTERS];
} qpt_slot;

/* Slots live in chunks that never move (the inline add holds the address of its slot). */
#define QPT_CHUNK 4096
#define QPT_MAX_CHUNKS 4096
static qpt_slot *chunks[QPT_MAX_CHUNKS];
static size_t n_slots;
static uint64_t addr_begin, addr_end, addr_phase;
static uint64_t at_phase[QPT_BLOCK_WORDS];
static int isa_a64;
static int out_fd = -1;

static int starts(const char *s, const char *prefix) { return strncmp(s, prefix, strlen(prefix)) == 0; }

/* Registers named in a "{r4, r5, d8-d11}" list (ranges expanded). */
static int list_regs(const char *ops) {
    const char *p = strchr(ops, '{');
    if (!p) return 1;
    int n = 0;
    for (p++; *p && *p != '}'; ) {
        while (*p == ' ' || *p == ',') p++;
        if (!*p || *p == '}') break;
        const char *tok = p;
        while (*p && *p != ',' && *p != '}') p++;
        const char *dash = memchr(tok, '-', (size_t)(p - tok));
        if (dash) {
            long a = strtol(tok + 1, NULL, 10), b = strtol(dash + 2, NULL, 10);
            n += (b >= a) ? (int)(b - a + 1) : 1;
        } else {
            n++;
        }
    }
    return n > 0 ? n : 1;
}

/* Precision of an FP instruction: .f64 suffix (Thumb) or a d register / .2d arrangement (A64). */
static int is_f64(const char *mnem, const char *ops) {
    if (strstr(mnem, ".f64")) return 1;
    if (isa_a64) {
        if (strstr(ops, ".2d") || strstr(ops, ".1d")) return 1;
        while (*ops == ' ') ops++;
        return ops[0] == 'd';
    }
    return 0;
}

static int classify_thumb(const char *m, const char *ops, int *regs) {
    if (m[0] == 'v') {
        int d = is_f64(m, ops);
        if (starts(m, "vdiv") || starts(m, "vsqrt")) return d ? QPT_FP_DIVSQRT_F64 : QPT_FP_DIVSQRT_F32;
        if (starts(m, "vfm") || starts(m, "vfnm") || starts(m, "vmla") || starts(m, "vmls") || starts(m, "vnml"))
            return d ? QPT_FP_MAC_F64 : QPT_FP_MAC_F32;
        if (starts(m, "vadd") || starts(m, "vsub") || starts(m, "vmul") || starts(m, "vnmul") || starts(m, "vabs")
            || starts(m, "vneg") || starts(m, "vmaxnm") || starts(m, "vminnm"))
            return d ? QPT_FP_ADDMUL_F64 : QPT_FP_ADDMUL_F32;
        if (starts(m, "vldr")) return QPT_FP_LOAD;
        if (starts(m, "vstr")) return QPT_FP_STORE;
        if (starts(m, "vldm") || starts(m, "vpop")) { *regs = list_regs(ops); return QPT_FP_LOAD_MULTI; }
        if (starts(m, "vstm") || starts(m, "vpush")) { *regs = list_regs(ops); return QPT_FP_STORE_MULTI; }
        return QPT_FP_OTHER;
    }
    if (starts(m, "ldm") || starts(m, "pop")) { *regs = list_regs(ops); return QPT_LOAD_MULTI; }
    if (starts(m, "stm") || starts(m, "push")) { *regs = list_regs(ops); return QPT_STORE_MULTI; }
    if (starts(m, "ldr") || starts(m, "lda")) return QPT_LOAD;
    if (starts(m, "str") || starts(m, "stl")) return QPT_STORE;
    if (starts(m, "sdiv") || starts(m, "udiv")) return QPT_DIV;
    if (starts(m, "mul") || starts(m, "mla") || starts(m, "mls") || strstr(m, "mull") || strstr(m, "mlal")
        || starts(m, "smla") || starts(m, "smul") || starts(m, "smml") || starts(m, "smua") || starts(m, "smus"))
        return QPT_MUL;
    if (starts(m, "cbz") || starts(m, "cbnz") || starts(m, "tbb") || starts(m, "tbh")) return QPT_BRANCH;
    if (m[0] == 'b' && !starts(m, "bic") && !starts(m, "bfi") && !starts(m, "bfc") && !starts(m, "bkpt"))
        return QPT_BRANCH;
    return QPT_ALU;
}

static int fp_reg_operand(const char *ops) {
    while (*ops == ' ') ops++;
    return ops[0] == 's' || ops[0] == 'd' || ops[0] == 'q' || ops[0] == 'v' || ops[0] == 'h' || ops[0] == 'b';
}

static int classify_a64(const char *m, const char *ops, int *regs) {
    int pair = starts(m, "ldp") || starts(m, "stp") || starts(m, "ldnp") || starts(m, "stnp");
    if (starts(m, "ld")) {
        int fp = fp_reg_operand(ops) && !starts(ops, " sp");
        if (pair) { *regs = 2; return fp ? QPT_FP_LOAD_MULTI : QPT_LOAD_MULTI; }
        return fp ? QPT_FP_LOAD : QPT_LOAD;
    }
    if (starts(m, "st")) {
        int fp = fp_reg_operand(ops) && !starts(ops, " sp");
        if (pair) { *regs = 2; return fp ? QPT_FP_STORE_MULTI : QPT_STORE_MULTI; }
        return fp ? QPT_FP_STORE : QPT_STORE;
    }
    if (m[0] == 'f' || starts(m, "scvtf") || starts(m, "ucvtf")) {
        int d = is_f64(m, ops);
        if (starts(m, "fdiv") || starts(m, "fsqrt")) return d ? QPT_FP_DIVSQRT_F64 : QPT_FP_DIVSQRT_F32;
        if (starts(m, "fmadd") || starts(m, "fmsub") || starts(m, "fnmadd") || starts(m, "fnmsub")
            || starts(m, "fmla") || starts(m, "fmls"))
            return d ? QPT_FP_MAC_F64 : QPT_FP_MAC_F32;
        if (starts(m, "fadd") || starts(m, "fsub") || starts(m, "fmul") || starts(m, "fnmul") || starts(m, "fabs")
            || starts(m, "fneg") || starts(m, "fmax") || starts(m, "fmin") || starts(m, "faddp"))
            return d ? QPT_FP_ADDMUL_F64 : QPT_FP_ADDMUL_F32;
        return QPT_FP_OTHER;
    }
    if (starts(m, "sdiv") || starts(m, "udiv")) return QPT_DIV;
    if (starts(m, "mul") || starts(m, "madd") || starts(m, "msub") || starts(m, "mneg") || starts(m, "smull")
        || starts(m, "umull") || starts(m, "smaddl") || starts(m, "umaddl") || starts(m, "smulh")
        || starts(m, "umulh") || starts(m, "smsubl") || starts(m, "umsubl"))
        return QPT_MUL;
    if (m[0] == 'b' && !starts(m, "bic") && !starts(m, "bfi") && !starts(m, "bfx") && !starts(m, "bfm")
        && !starts(m, "bfc") && !starts(m, "bsl") && !starts(m, "bif") && !starts(m, "bit"))
        return QPT_BRANCH;
    if (starts(m, "cbz") || starts(m, "cbnz") || starts(m, "tbz") || starts(m, "tbnz") || starts(m, "ret")
        || starts(m, "br") || starts(m, "blr"))
        return QPT_BRANCH;
    return QPT_ALU;
}

static int classify(const char *disas, int *regs) {
    char mnem[32];
    int i = 0;
    *regs = 0;
    while (*disas == ' ' || *disas == '\t') disas++;
    while (disas[i] && !isspace((unsigned char)disas[i]) && i < 31) {
        mnem[i] = (char)tolower((unsigned char)disas[i]);
        i++;
    }
    mnem[i] = 0;
    const char *ops = disas + i;
    return isa_a64 ? classify_a64(mnem, ops, regs) : classify_thumb(mnem, ops, regs);
}

static void write_all(const void *buf, size_t n) {
    const char *p = buf;
    while (n > 0 && out_fd >= 0) {
        ssize_t w = write(out_fd, p, n);
        if (w <= 0) return;
        p += w;
        n -= (size_t)w;
    }
}

static qpt_slot *slot_at(size_t i) { return &chunks[i / QPT_CHUNK][i % QPT_CHUNK]; }

/* Instructions and counters executed since the begin marker, summed over the slots. */
static void totals(uint64_t out[QPT_BLOCK_WORDS]) {
    memset(out, 0, sizeof(uint64_t) * QPT_BLOCK_WORDS);
    for (size_t i = 0; i < n_slots; i++) {
        const qpt_slot *s = slot_at(i);
        uint64_t e = s->execs;
        if (!e) continue;
        out[0] += e * s->n_insns;
        for (int k = 0; k < s->n_kinds; k++) out[1 + s->kind[k]] += e * s->count[k];
    }
}

static void on_begin(unsigned int vcpu, void *ud) {
    (void)vcpu; (void)ud;
    for (size_t i = 0; i < n_slots; i++) slot_at(i)->execs = 0;
    memset(at_phase, 0, sizeof at_phase);
}

static void on_phase(unsigned int vcpu, void *ud) {
    (void)vcpu; (void)ud;
    totals(at_phase);
}

static void on_end(unsigned int vcpu, void *ud) {
    (void)vcpu; (void)ud;
    uint64_t rec[QPT_RECORD_WORDS];
    rec[0] = QPT_MAGIC;
    totals(rec + 1);
    memcpy(rec + 1 + QPT_BLOCK_WORDS, at_phase, sizeof at_phase);
    write_all(rec, sizeof rec);
}

static qpt_slot *new_slot(void) {
    size_t chunk = n_slots / QPT_CHUNK;
    if (chunk >= QPT_MAX_CHUNKS) return NULL;
    if (!chunks[chunk] && !(chunks[chunk] = calloc(QPT_CHUNK, sizeof(qpt_slot)))) return NULL;
    return slot_at(n_slots++);
}

static void tb_trans(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
    (void)id;
    size_t n = qemu_plugin_tb_n_insns(tb);
    uint32_t per_class[QPT_N_COUNTERS] = {0};
    for (size_t i = 0; i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        char *d = qemu_plugin_insn_disas(insn);
        int regs;
        int c = classify(d ? d : "", &regs);
        free(d);
        per_class[c]++;
        per_class[QPT_MULTI_REGS] += (uint32_t)regs;
        uint64_t va = qemu_plugin_insn_vaddr(insn);
        if (va == addr_begin) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_begin, QEMU_PLUGIN_CB_NO_REGS, NULL);
        if (va == addr_end) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_end, QEMU_PLUGIN_CB_NO_REGS, NULL);
        if (addr_phase && va == addr_phase)
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_phase, QEMU_PLUGIN_CB_NO_REGS, NULL);
    }
    qpt_slot *slot = new_slot();
    if (!slot) {
        fprintf(stderr, "qpt_counter: more than %d translated blocks\n", QPT_CHUNK * QPT_MAX_CHUNKS);
        abort(); /* a count that silently stopped would be wrong: end the emulation instead */
    }
    slot->n_insns = (uint32_t)n;
    for (int c = 0; c < QPT_N_COUNTERS; c++) {
        if (!per_class[c]) continue;
        slot->kind[slot->n_kinds] = (uint8_t)c;
        slot->count[slot->n_kinds++] = per_class[c];
    }
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &slot->execs, 1);
}

static void at_exit(qemu_plugin_id_t id, void *p) {
    (void)id; (void)p;
    if (out_fd >= 0) close(out_fd);
}

QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv) {
    (void)info;
    const char *out = NULL;
    for (int i = 0; i < argc; i++) {
        if (starts(argv[i], "begin=")) addr_begin = strtoull(argv[i] + 6, NULL, 0) & ~1ull;
        else if (starts(argv[i], "end=")) addr_end = strtoull(argv[i] + 4, NULL, 0) & ~1ull;
        else if (starts(argv[i], "phase=")) addr_phase = strtoull(argv[i] + 6, NULL, 0) & ~1ull;
        else if (starts(argv[i], "isa=")) isa_a64 = strcmp(argv[i] + 4, "a64") == 0;
        else if (starts(argv[i], "out=")) out = argv[i] + 4;
    }
    if (!addr_begin || !addr_end || !out) {
        fprintf(stderr, "qpt_counter: needs begin=, end= and out= arguments\n");
        return -1;
    }
    out_fd = open(out, O_WRONLY);
    if (out_fd < 0) {
        perror("qpt_counter: out");
        return -1;
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, tb_trans);
    qemu_plugin_register_atexit_cb(id, at_exit, NULL);
    return 0;
}
