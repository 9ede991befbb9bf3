/* Cortex-M platform of the target firmware: vector table, reset (FPU on, .data, .bss), a heap for
 * newlib's malloc, the stack paint for the high-water mark, fault handlers, and the counter:
 * SysTick on the emulated mps2 boards (QPT_COUNTER_SYSTICK; with QEMU's -icount one tick is a
 * fixed number of instructions), the DWT cycle counter on a board (QPT_COUNTER_DWT). */
#include <errno.h>
#include <stddef.h>
#include <string.h>
#include "qpt_fw.h"

extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
extern char _heap_start, _heap_end, _stack_limit;
int qpt_main(void);
void Reset_Handler(void);

#define PAINT 0x5A17C0DEu
/* Stack below paint_top is painted before each QP and scanned from the bottom after it. Only what
 * can have changed since the last scan is painted again: the words from the lowest one the last QP
 * used (everything below it still holds the paint) up to paint_top, and QPT_PAINT_SLACK bytes more
 * for the replay loop's own calls between the scan and the next paint (its I/O frames are a few
 * hundred bytes below the loop's). The first paint covers the whole stack. */
#ifndef QPT_PAINT_SLACK
#define QPT_PAINT_SLACK 8192u
#endif
static uint32_t *paint_top, *clean_below;

static void fault_exit(void) { qpt_exit(70); }
void Fault_Handler(void) { fault_exit(); }
void Default_Handler(void) { fault_exit(); }

__attribute__((section(".isr_vector"), used)) void (*const qpt_vectors[16])(void) = {
    (void (*)(void))(&_estack), Reset_Handler, Default_Handler, Fault_Handler, Fault_Handler, Fault_Handler,
    Fault_Handler, 0, 0, 0, 0, Default_Handler, Default_Handler, 0, Default_Handler, Default_Handler,
};

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

#ifdef QPT_COUNTER_DWT
#define DEMCR (*(volatile uint32_t *)0xE000EDFCu)
#define DWT_CTRL (*(volatile uint32_t *)0xE0001000u)
#define DWT_CYCCNT (*(volatile uint32_t *)0xE0001004u)
#define DWT_LAR (*(volatile uint32_t *)0xE0001FB0u)
const char *const qpt_counter_name = "cycles";
static void counter_init(void) {
    DEMCR |= 1u << 24; /* TRCENA */
    DWT_LAR = 0xC5ACCE55u; /* unlock (Cortex-M7) */
    DWT_CYCCNT = 0;
    DWT_CTRL |= 1u;
}
uint32_t qpt_counter_now(void) { return DWT_CYCCNT; }
uint32_t qpt_counter_delta(uint32_t t0, uint32_t t1) { return t1 - t0; }
#else
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
const char *const qpt_counter_name = "ticks";
static void counter_init(void) { SYST_RVR = 0x00FFFFFFu; SYST_CVR = 0; SYST_CSR = 5u; /* on, CPU clock, no IRQ */ }
uint32_t qpt_counter_now(void) { return SYST_CVR; }
uint32_t qpt_counter_delta(uint32_t t0, uint32_t t1) { return (t0 - t1) & 0x00FFFFFFu; }
#endif

#ifdef QPT_CACHES
/* Cortex-M7 instruction and data caches on (architectural SCB registers). */
#define SCB_CCR (*(volatile uint32_t *)0xE000ED14u)
#define SCB_ICIALLU (*(volatile uint32_t *)0xE000EF50u)
#define SCB_CSSELR (*(volatile uint32_t *)0xE000ED84u)
#define SCB_CCSIDR (*(volatile uint32_t *)0xE000ED80u)
#define SCB_DCISW (*(volatile uint32_t *)0xE000EF60u)
static void caches_on(void) {
    __asm__ volatile("dsb\n isb" ::: "memory");
    SCB_ICIALLU = 0;
    __asm__ volatile("dsb\n isb" ::: "memory");
    SCB_CCR |= 1u << 17; /* IC */
    SCB_CSSELR = 0;
    __asm__ volatile("dsb" ::: "memory");
    uint32_t ccsidr = SCB_CCSIDR;
    uint32_t sets = (ccsidr >> 13) & 0x7FFFu, ways = (ccsidr >> 3) & 0x3FFu;
    for (uint32_t s = 0; s <= sets; s++)
        for (uint32_t w = 0; w <= ways; w++) SCB_DCISW = (s << 5) | (w << 30);
    __asm__ volatile("dsb" ::: "memory");
    SCB_CCR |= 1u << 16; /* DC */
    __asm__ volatile("dsb\n isb" ::: "memory");
}
#endif

void qpt_platform_init(void) { counter_init(); }

static uint32_t *current_sp(void) {
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

void qpt_stack_paint(void) {
    uint32_t *limit = (uint32_t *)&_stack_limit;
    paint_top = current_sp() - 16; /* leave this frame's red zone alone */
    uint32_t *p = clean_below ? clean_below - QPT_PAINT_SLACK / 4 : limit;
    if (p < limit) p = limit;
    for (; p < paint_top; p++) *p = PAINT;
}

size_t qpt_stack_used(void) {
    uint32_t *p = (uint32_t *)&_stack_limit;
    if (*p != PAINT) qpt_exit(71); /* the solve used the whole stack: its peak is unknown, memory corrupt */
    while (p < paint_top && *p == PAINT) p++;
    clean_below = p;
    return (size_t)((char *)paint_top - (char *)p) + 64;
}

static char *brk_now;
void *_sbrk(ptrdiff_t incr) {
    if (!brk_now) brk_now = &_heap_start;
    if (brk_now + incr > &_heap_end) { errno = ENOMEM; return (void *)-1; }
    char *old = brk_now;
    brk_now += incr;
    return old;
}

void Reset_Handler(void) {
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11 full access: the FPU */
    __asm__ volatile("dsb\n isb" ::: "memory");
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
#ifdef QPT_CACHES
    caches_on();
#endif
    qpt_exit(qpt_main());
}

/* newlib hooks the image never uses for I/O (it has its own semihosting calls) */
int _close(int f) { (void)f; return -1; }
int _fstat(int f, void *st) { (void)f; (void)st; return -1; }
int _isatty(int f) { (void)f; return 0; }
int _lseek(int f, int o, int w) { (void)f; (void)o; (void)w; return -1; }
int _read(int f, void *b, int n) { (void)f; (void)b; (void)n; return -1; }
int _write(int f, const void *b, int n) { (void)f; (void)b; (void)n; return -1; }
void _exit(int code) { qpt_exit(code); }
int _kill(int pid, int sig) { (void)pid; (void)sig; return -1; }
int _getpid(void) { return 1; }
