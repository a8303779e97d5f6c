# drumdem: the native drum engine (yade-ext/) and its Python module.
# Build: scripts/setup.sh (installs Debian packages, then configures and builds here).
cmake_minimum_required(VERSION 3.18)
project(drumdem LANGUAGES CXX VERSION 0.1.0)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

# The project runs on Debian's interpreter everywhere (not the pyenv one on PATH).
set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter")
find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Boost 1.74 REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)

# Portable by default: baseline x86-64, with the pair kernel also compiled for AVX2 and
# AVX-512 and chosen at run time from the CPU (yade-ext/include/drumdem/Kernel.h), so a
# module built on one node runs on any x86-64 worker. ON compiles everything for this CPU
# only (-march=native; may SIGILL elsewhere); results are bit-identical either way.
option(DRUMDEM_NATIVE_ARCH "Compile for this machine's CPU only (-march=native)" OFF)

add_subdirectory(yade-ext)
