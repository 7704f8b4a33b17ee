#include <torch/csrc/autograd/profiler_kineto.h>
namespace P = torch::autograd::profiler;
namespace I = torch::profiler::impl;
extern "C" void gtpcl_prof_start() {
  I::ProfilerConfig cfg(I::ProfilerState::KINETO, true, false);
  std::set<I::ActivityType> acts{I::ActivityType::CPU};
  P::prepareProfiler(cfg, acts);
  P::enableProfiler(cfg, acts);
}
extern "C" void gtpcl_prof_stop(const char* path) {
  auto r = P::disableProfiler();
  r->save(std::string(path));
}
