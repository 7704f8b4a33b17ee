// CPU autocast (bf16 mixed precision) for gtpcl: tch exposes autocast for CUDA only, so
// these three calls switch libtorch's own CPU autocast on and off around a closure, the
// same machinery as PyTorch's `torch.autocast("cpu", dtype=torch.bfloat16)`.
//
// The five functions are declared here as ATen/autocast_mode.h declares them (exported by
// libtorch_cpu), with only the two light c10 headers their types need: including
// autocast_mode.h pulls in all of ATen and costs ~15 s of compile per build profile.
#include <c10/core/DeviceType.h>
#include <c10/core/ScalarType.h>
#include <c10/macros/Export.h>

namespace at {
using c10::DeviceType;
using c10::ScalarType;
constexpr DeviceType kCPU = DeviceType::CPU;
constexpr ScalarType kBFloat16 = ScalarType::BFloat16;
namespace autocast {
TORCH_API bool is_autocast_enabled(at::DeviceType device_type);
TORCH_API void set_autocast_enabled(at::DeviceType device_type, bool enabled);
TORCH_API void set_autocast_dtype(at::DeviceType device_type, at::ScalarType dtype);
TORCH_API void clear_cache();
TORCH_API int increment_nesting();
TORCH_API int decrement_nesting();
}  // namespace autocast
}  // namespace at

extern "C" {

// Enables (or disables) CPU autocast to bfloat16; returns whether it was enabled.
bool gtpcl_autocast_cpu_enter(bool enabled) {
  bool prev = at::autocast::is_autocast_enabled(at::kCPU);
  at::autocast::set_autocast_enabled(at::kCPU, enabled);
  at::autocast::set_autocast_dtype(at::kCPU, at::kBFloat16);
  at::autocast::increment_nesting();
  return prev;
}

// Restores the state `prev` returned by enter; clears the cast cache at the outermost exit.
void gtpcl_autocast_cpu_exit(bool prev) {
  if (at::autocast::decrement_nesting() == 0) {
    at::autocast::clear_cache();
  }
  at::autocast::set_autocast_enabled(at::kCPU, prev);
}

// Whether CPU autocast is on.
bool gtpcl_autocast_cpu_enabled() { return at::autocast::is_autocast_enabled(at::kCPU); }
}
