/* Allocation counter, linked with -Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc,--wrap=free:
 * every heap call made by the solver code inside this library goes through these wrappers, so the
 * caller can tell whether update/solve allocate after setup. */
#include <stddef.h>
#include "qpb_mpc.h"

void* __real_malloc(size_t size);
void* __real_calloc(size_t count, size_t size);
void* __real_realloc(void* ptr, size_t size);
void __real_free(void* ptr);

static long qpb_calls = 0;
static long qpb_bytes = 0;

void* __wrap_malloc(size_t size) { qpb_calls++; qpb_bytes += (long)size; return __real_malloc(size); }
void* __wrap_calloc(size_t count, size_t size) {
  qpb_calls++; qpb_bytes += (long)(count * size); return __real_calloc(count, size);
}
void* __wrap_realloc(void* ptr, size_t size) { qpb_calls++; qpb_bytes += (long)size; return __real_realloc(ptr, size); }
void __wrap_free(void* ptr) { if (ptr) qpb_calls++; __real_free(ptr); }

long qpb_alloc_calls(void) { return qpb_calls; }
long qpb_alloc_bytes(void) { return qpb_bytes; }
