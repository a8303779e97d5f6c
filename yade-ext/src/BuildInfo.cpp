#include "drumdem/BuildInfo.h"

#include <omp.h>

namespace drumdem {
std::string buildCompiler() {
#if defined(__clang__)
    return std::string("clang ") + __clang_version__;
#elif defined(__GNUC__)
    return std::string("g++ ") + __VERSION__;
#else
    return "unknown";
#endif
}
int openmpMaxThreads() { return omp_get_max_threads(); }
}  // namespace drumdem
