#!/usr/bin/env bash
# Builds gridffi and lays out an installable gridcore package under PREFIX:
#   PREFIX/include/gridcore.h
#   PREFIX/lib/libgridcore.a, PREFIX/lib/libgridcore.so   (soname libgridcore.so)
#   PREFIX/lib/cmake/gridcore/gridcoreConfig.cmake (+ ConfigVersion)   find_package(gridcore)
#   PREFIX/lib/pkgconfig/gridcore.pc                                     pkg-config gridcore
# Usage: gridffi/package.sh [PREFIX]   (default: target/gridcore-pkg, the "build tree" package)
# GRIDCORE_SANITIZE=address builds the library with AddressSanitizer (nightly Rust,
# -Zsanitizer=address) for linking into programs built with -fsanitize=address.
# GRIDCORE_FEATURES=infer adds the segmenter (gridcore_segmenter_*, contract-v1 models through
# ONNX Runtime, loaded at run time); the package then defines GRIDCORE_INFER for its users
# (CMake: gridcore_INFER is TRUE and the targets carry the definition; pkg-config: in Cflags).
# GRIDCORE_FEATURES=cuda or tensorrt add those execution providers too (and define
# GRIDCORE_INFER_CUDA, GRIDCORE_INFER_TENSORRT).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
prefix=$(realpath -m "${1:-$root/target/gridcore-pkg}")
target_dir=${CARGO_TARGET_DIR:-$root/target}
version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$root/gridffi/Cargo.toml" | head -1)
features=${GRIDCORE_FEATURES:-}
feature_args=()
defines=() # what the package's users get defined
if [ -n "$features" ]; then
    feature_args=(--features "$features")
    case ",$features," in
    *,infer,* | *,cuda,* | *,tensorrt,*) defines+=(GRIDCORE_INFER) ;;
    esac
    case ",$features," in
    *,cuda,* | *,tensorrt,*) defines+=(GRIDCORE_INFER_CUDA) ;;
    esac
    case ",$features," in
    *,tensorrt,*) defines+=(GRIDCORE_INFER_TENSORRT) ;;
    esac
fi
cmake_defines=$(IFS=';' && echo "${defines[*]}")
pc_defines=$(for d in "${defines[@]}"; do printf ' -D%s' "$d"; done)

case "${GRIDCORE_SANITIZE:-}" in
"")
    cargo build --release -p gridffi --manifest-path "$root/Cargo.toml" "${feature_args[@]}"
    lib_dir=$target_dir/release
    ;;
address)
    # A target triple keeps the flag off build scripts; a target dir of its own keeps the
    # instrumented build apart from the plain one.
    host=$(rustc -vV | sed -n 's/^host: //p')
    RUSTFLAGS="-Zsanitizer=address" cargo +nightly build --release -p gridffi \
        --manifest-path "$root/Cargo.toml" --target "$host" --target-dir "$target_dir/asan" \
        "${feature_args[@]}"
    lib_dir=$target_dir/asan/$host/release
    ;;
*)
    echo "GRIDCORE_SANITIZE=$GRIDCORE_SANITIZE: only 'address' is supported" >&2
    exit 2
    ;;
esac
mkdir -p "$prefix/include" "$prefix/lib/cmake/gridcore" "$prefix/lib/pkgconfig"
install -m 644 "$root/include/gridcore.h" "$prefix/include/gridcore.h"
install -m 644 "$lib_dir/libgridffi.a" "$prefix/lib/libgridcore.a"
install -m 755 "$lib_dir/libgridffi.so" "$prefix/lib/libgridcore.so"

# What Rust's std needs from the system when linking the static library on Linux.
static_libs="pthread;dl;m;rt;util"

cat > "$prefix/lib/cmake/gridcore/gridcoreConfig.cmake" <<CMAKE
# gridcore $version: find_package(gridcore CONFIG REQUIRED), then
#   target_link_libraries(app gridcore::gridcore)   # static library
#   target_link_libraries(app gridcore::shared)     # shared library (libgridcore.so)
# gridcore_INFER: whether this package has the segmenter (built with GRIDCORE_FEATURES=infer).
get_filename_component(_gridcore_prefix "\${CMAKE_CURRENT_LIST_DIR}/../../.." ABSOLUTE)
set(gridcore_INFER $( [ -n "$cmake_defines" ] && echo TRUE || echo FALSE ))
if(NOT TARGET gridcore::gridcore)
  add_library(gridcore::gridcore STATIC IMPORTED)
  set_target_properties(gridcore::gridcore PROPERTIES
    IMPORTED_LOCATION "\${_gridcore_prefix}/lib/libgridcore.a"
    INTERFACE_INCLUDE_DIRECTORIES "\${_gridcore_prefix}/include"
    INTERFACE_COMPILE_DEFINITIONS "$cmake_defines"
    INTERFACE_LINK_LIBRARIES "$static_libs")
  add_library(gridcore::shared SHARED IMPORTED)
  set_target_properties(gridcore::shared PROPERTIES
    IMPORTED_LOCATION "\${_gridcore_prefix}/lib/libgridcore.so"
    IMPORTED_SONAME "libgridcore.so"
    INTERFACE_COMPILE_DEFINITIONS "$cmake_defines"
    INTERFACE_INCLUDE_DIRECTORIES "\${_gridcore_prefix}/include")
endif()
unset(_gridcore_prefix)
CMAKE

cat > "$prefix/lib/cmake/gridcore/gridcoreConfigVersion.cmake" <<CMAKE
set(PACKAGE_VERSION "$version")
if(PACKAGE_FIND_VERSION VERSION_GREATER PACKAGE_VERSION)
  set(PACKAGE_VERSION_COMPATIBLE FALSE)
else()
  string(REGEX MATCH "^[0-9]+\\\\.[0-9]+" _have "\${PACKAGE_VERSION}")
  string(REGEX MATCH "^[0-9]+\\\\.[0-9]+" _want "\${PACKAGE_FIND_VERSION}")
  # 0.x releases: minor versions are breaking.
  if(_have STREQUAL _want OR "\${PACKAGE_FIND_VERSION}" STREQUAL "")
    set(PACKAGE_VERSION_COMPATIBLE TRUE)
  else()
    set(PACKAGE_VERSION_COMPATIBLE FALSE)
  endif()
  if(PACKAGE_FIND_VERSION STREQUAL PACKAGE_VERSION)
    set(PACKAGE_VERSION_EXACT TRUE)
  endif()
endif()
CMAKE

cat > "$prefix/lib/pkgconfig/gridcore.pc" <<PC
prefix=$prefix
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: gridcore
Description: Multi-layer grid maps from LiDAR scans (C ABI)
Version: $version
Libs: -L\${libdir} -lgridcore
Libs.private: -lpthread -ldl -lm -lrt -lutil
Cflags: -I\${includedir}$pc_defines
PC
echo "gridcore $version${features:+ (features: $features)} packaged in $prefix"
