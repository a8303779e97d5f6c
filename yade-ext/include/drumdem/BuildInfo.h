#pragma once
#include <string>

namespace drumdem {
// What built this engine (recorded in every run.json).
std::string buildCompiler();
int openmpMaxThreads();
}  // namespace drumdem
