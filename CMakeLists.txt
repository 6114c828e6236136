cmake_minimum_required(VERSION 3.18...3.31)
project(${SKBUILD_PROJECT_NAME} LANGUAGES CXX)

if(NOT SKBUILD)
  message(WARNING "jbr is meant to be built by pip (scikit-build-core): run `pip install .`")
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

# Eigen comes from the cmeel-eigen wheel, installed under site-packages/cmeel.prefix,
# which CMake does not search by itself: add that folder below every prefix we know.
set(_jbr_prefixes ${CMAKE_PREFIX_PATH})
foreach(_p IN LISTS _jbr_prefixes)
  list(APPEND CMAKE_PREFIX_PATH "${_p}/cmeel.prefix")
endforeach()
find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])"
  OUTPUT_VARIABLE _jbr_purelib OUTPUT_STRIP_TRAILING_WHITESPACE)
list(APPEND CMAKE_PREFIX_PATH "${_jbr_purelib}/cmeel.prefix")
find_package(Eigen3 3.4 CONFIG REQUIRED)

set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG REQUIRED)

# batch.cpp first: it is most of the build (the kernel at five block widths), and ninja
# starts the sources in this order, so the other core compiles the rest beside it
# (a wheel build 95-96 s with it last, 81-84 s first, on this 2-core machine)
pybind11_add_module(_core MODULE
  cpp/src/batch.cpp
  cpp/bindings/bind_kernel.cpp
  cpp/bindings/module.cpp
  cpp/bindings/bind_flow.cpp
  cpp/bindings/bind_observe.cpp
  cpp/src/flow.cpp)
target_include_directories(_core PRIVATE cpp/include)
target_link_libraries(_core PRIVATE Eigen3::Eigen)

# Local builds target the host CPU (AVX2/FMA here); set JBR_PORTABLE=ON for a
# distributable wheel. No -ffast-math: it breaks std::isfinite (blow-up detection).
option(JBR_PORTABLE "Build for baseline x86-64 instead of the host CPU" OFF)
# -ffp-contract=off: every a*b + c rounds twice, as written, in scalar and vector code
# alike. With contraction GCC fuses differently in a 1-, 2- or 16-lane block (measured:
# the friction's (beta*|v| + F_c)*tanh and the piston's force sum moved dv/dt in the
# last bit in 2-lane blocks only), and a run's result must not depend on its block's
# width. Eigen's exp keeps its explicit FMAs. Its cost was within this machine's noise
# in an A/B of alternating builds (single runs and 128-run batches).
target_compile_options(_core PRIVATE -O3 -fno-math-errno -fno-trapping-math -ffp-contract=off)
if(NOT JBR_PORTABLE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag("-march=native" _jbr_has_march_native)
  if(_jbr_has_march_native)
    target_compile_options(_core PRIVATE -march=native)
    # GCC's tuning for recent Xeons auto-vectorises at 256 bits even with AVX-512; the
    # kernel's per-lane loops (flow table, attenuation, stop force) gain 1.3x at 512
    # (bench/RESULTS.md, engine). Eigen's own packets are 512-bit either way.
    check_cxx_compiler_flag("-mprefer-vector-width=512" _jbr_has_prefer_512)
    if(_jbr_has_prefer_512)
      target_compile_options(_core PRIVATE -mprefer-vector-width=512)
    endif()
  endif()
endif()
find_package(Threads REQUIRED)
target_link_libraries(_core PRIVATE Threads::Threads)
target_compile_definitions(_core PRIVATE JBR_VERSION="${SKBUILD_PROJECT_VERSION}")

install(TARGETS _core DESTINATION ${SKBUILD_PROJECT_NAME})
