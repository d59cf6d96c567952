#pragma once
// The process's allocator policy, set once by a program's main (the scanpipe command and
// the benchmarks), before any work.

namespace scanpipe {

// Keeps freed memory in the process for the next allocation instead of handing it back to
// the kernel. glibc maps every large block afresh and unmaps it on free (or trims the heap
// top), so each run of a stage touches its arrays' pages anew; a page fault costs about
// 15 us on the machines measured (docs/simplification.md, "Target counts"), which made a
// repeated 150,000-point simplification half as slow again. Blocks up to 32 MB come from
// the heap and stay; larger ones are still mapped. No-op where the C library is not glibc.
void keep_freed_memory();

}  // namespace scanpipe
