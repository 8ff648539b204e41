// The SAD band kernel for the baseline instruction set (SSE2 on x86-64).
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "stereo_kernel.hpp"

namespace excavision::stereo_detail {
#define KERNEL_ENTRY run_band_baseline
#include "stereo_kernel.inl"
#undef KERNEL_ENTRY
}  // namespace excavision::stereo_detail
