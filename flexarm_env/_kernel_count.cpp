/* The counting build of the compiled kernel: _kernel.c itself, compiled as C++ with every double a counting
 * flop_t (_flops.h). setup.py builds it as flexarm_env._kernel_count; flexarm_env.compiled.count_flops loads it
 * and runs an env's steps through it. Its numbers are the operations of _kernel.c's source, per call. */
#define FLEXARM_COUNT_FLOPS 1
#include "_flops.h"

extern "C" {
#include "_kernel.c"
}
