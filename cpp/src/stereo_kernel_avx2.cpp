// The SAD band kernel built for AVX2 (16 disparities per 256-bit vector instead of 8), selected at
// run time when the CPU has it. The target pragma comes after every include, and the kernel uses
// no inline library code, so nothing AVX2 can leak into baseline code through the linker.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "stereo_kernel.hpp"

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#include <immintrin.h>
#pragma GCC push_options
#pragma GCC target("avx2")
namespace excavision::stereo_detail {
#define KERNEL_ENTRY run_band_avx2
#define KERNEL_AVX2 1
#include "stereo_kernel.inl"
#undef KERNEL_AVX2
#undef KERNEL_ENTRY
}  // namespace excavision::stereo_detail
#pragma GCC pop_options
#else
namespace excavision::stereo_detail {
void run_band_avx2(const KernelBand& band) { run_band_baseline(band); }
}  // namespace excavision::stereo_detail
#endif
