# The C++ core is a plain library (no Python in it); bindings/ is a thin pybind11 layer.
file(GLOB DRUMDEM_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(drumdem_core STATIC ${DRUMDEM_CORE_SOURCES})
target_include_directories(drumdem_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(drumdem_core PUBLIC Eigen3::Eigen Boost::headers OpenMP::OpenMP_CXX)
target_compile_options(drumdem_core PRIVATE -Wall -Wextra -O3)
if(DRUMDEM_NATIVE_ARCH)
  target_compile_options(drumdem_core PUBLIC -march=native)
  target_compile_definitions(drumdem_core PRIVATE DRUMDEM_NATIVE_BUILD)
else()
  # The portable build's per-ISA kernels (src/Kernels.cpp): generic tuning turns the vector
  # gathers off, and without them GCC leaves the pair loop scalar; allowing them gives the
  # AVX-512 path the loop -march=native gives. A tuning flag: no instruction outside each
  # function's target ISA is used, and the baseline path stays SSE2.
  set_source_files_properties(src/Kernels.cpp PROPERTIES COMPILE_OPTIONS
    "-mtune-ctrl=use_gather_2parts,use_gather_4parts,use_gather")
endif()
# Bit-for-bit reproducibility: no contraction into FMA that could differ between code paths.
target_compile_options(drumdem_core PUBLIC -ffp-contract=off)
# sqrt need not set errno: lets the pair pass vectorize (IEEE results unchanged).
target_compile_options(drumdem_core PRIVATE -fno-math-errno -fno-trapping-math)

file(GLOB DRUMDEM_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cpp)
pybind11_add_module(_drumdem ${DRUMDEM_BINDING_SOURCES})
target_link_libraries(_drumdem PRIVATE drumdem_core)
# The module lands inside the Python package so `import drumdem._drumdem` works in place
# (a profiling build can put it elsewhere).
set(DRUMDEM_MODULE_DIR ${PROJECT_SOURCE_DIR}/python/drumdem CACHE PATH "where _drumdem*.so goes")
set_target_properties(_drumdem PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${DRUMDEM_MODULE_DIR})
