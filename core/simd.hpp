#pragma once
// SCANPIPE_TARGET_CLONES before a function with a hot vectorizable loop compiles it twice,
// for AVX2 and for baseline x86-64, and picks one at load time (GCC's target_clones): the
// wide vectors where the CPU has them, one portable binary. No FMA contraction in either
// clone (ISO mode), so both give the same results to the bit.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define SCANPIPE_TARGET_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SCANPIPE_TARGET_CLONES
#endif
