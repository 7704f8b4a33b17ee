// CPU autocast (bf16 mixed precision) for gtpcl: tch exposes autocast for CUDA only, so
// these three calls switch libtorch's own CPU autocast on and off around a closure, the
// same machinery as PyTorch's `torch.autocast("cpu", dtype=torch.bfloat16)`.
#include <ATen/autocast_mode.h>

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
