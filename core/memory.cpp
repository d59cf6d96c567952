#include "core/memory.hpp"

// <malloc.h> first: the test for glibc needs a C library header included, and until this
// one was, the test was always false and the policy never set (docs/pipeline.md).
#if __has_include(<malloc.h>)
#include <malloc.h>
#endif

namespace scanpipe {

void keep_freed_memory() {
#if defined(__GLIBC__) && defined(M_MMAP_THRESHOLD)
  mallopt(M_MMAP_THRESHOLD, 32 << 20);  // glibc's largest allowed threshold
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

}  // namespace scanpipe
