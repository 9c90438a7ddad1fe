#!/usr/bin/env bash
# Build a minimal ROS 2 interface package with a BOUNDED message type, hydro_ftc_msgs/msg/Sample
# (uint32 token, float64[<=32] data), for rclpy from the PyPI Jazzy wheels of .venv, without
# CMake/ament: the wheels carry no ament_cmake core nor python_cmake_module, and their CMake
# configs name the wheel build machine's /opt/python/cp311-cp311 Python/numpy include paths. It
# runs the venv's rosidl generators directly (adapter, type description, C, typesupport
# fastrtps_c / introspection_c / the typesupport_c dispatch, Python) and compiles the generated
# sources with gcc/g++ as the wheels' rosidl_*_generate_interfaces.cmake files would (~5 s).
#
#   tools/build_bounded_msgs.sh [OUT_DIR]        (default: out/hydro_ftc_msgs)
#   PY=...      the venv's python (default .venv/bin/python)
#   DATA_DECL=  the payload field's type (default float64[<=32]; float64[] builds a look-alike
#               unbounded Sample of the same DDS type name - a hostile writer for measurements)
# Use: LD_LIBRARY_PATH=OUT_DIR/lib PYTHONPATH=OUT_DIR/python .venv/bin/python ...
# (LD_LIBRARY_PATH is needed: the typesupport_c dispatch finds the fastrtps_c library by name.)
# A measurement tool for docs/security.md (oversize samples); not used by bootstrap or the nodes.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PY:-$root/.venv/bin/python}"
OUT="$(mkdir -p "${1:-$root/out/hydro_ftc_msgs}" && cd "${1:-$root/out/hydro_ftc_msgs}" && pwd)"
PKG=hydro_ftc_msgs
DATA_DECL="${DATA_DECL:-float64[<=32]}"   # the payload field's type (a measurement may try float64[])
JOBS="${JOBS:-1}"
# the venv prefix (sys.prefix), where the wheels put share/, include/, lib/
V="$(_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$PY" -c 'import sys; print(sys.prefix)')"
PYINC="$(_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
NPINC="$(_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$PY" -c 'import numpy; print(numpy.get_include())')"
EXT="$(_ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$PY" -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')"
run_py() { _ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$PY" "$@"; }   # generators need no ROS libraries

B="$OUT/build"
rm -rf "$B" "$OUT/lib" "$OUT/python"
mkdir -p "$B/src/msg" "$OUT/lib" "$OUT/python/$PKG/msg"
cat > "$B/src/msg/Sample.msg" <<MSG
# One sample of the hydro_ftc graph with a bounded payload: a reader's history can be
# preallocated at the type's maximum serialized size, so an oversize sample is refused by DDS.
uint32 token
$DATA_DECL data
MSG

# 1. .msg -> .idl (rosidl_adapter)
printf '{"non_idl_tuples": ["%s:msg/Sample.msg"]}\n' "$B/src" > "$B/adapter.json"
run_py -m rosidl_adapter --package-name "$PKG" --arguments-file "$B/adapter.json" \
  --output-dir "$B/idl" --output-file "$B/idl_tuples.txt"
IDL_TUPLE="$B/idl:msg/Sample.idl"
IFACE="$B/src/msg/Sample.msg"

# 2. type description / RIHS01 hash (rosidl_generator_type_description)
cat > "$B/td.json" <<J
{"package_name": "$PKG", "idl_tuples": ["$IDL_TUPLE"],
 "output_dir": "$B/rosidl_generator_type_description/$PKG", "include_paths": []}
J
run_py "$V/lib/rosidl_generator_type_description/rosidl_generator_type_description" \
  --generator-arguments-file "$B/td.json"
TD_TUPLE="msg/Sample.idl:$B/rosidl_generator_type_description/$PKG/msg/Sample.json"

gen_args() {  # gen_args NAME  -> $B/NAME.json for the generator NAME
  cat > "$B/$1.json" <<J
{"package_name": "$PKG", "idl_tuples": ["$IDL_TUPLE"], "ros_interface_dependencies": [],
 "output_dir": "$B/$1/$PKG", "template_dir": "$V/share/$1/resource",
 "target_dependencies": ["$B/idl/msg/Sample.idl"],
 "type_description_tuples": ["$TD_TUPLE"], "ros_interface_files": ["$IFACE"]}
J
}
visibility() {  # visibility GENERATOR : configure_file(... @ONLY) of its visibility header
  sed -e "s/@PROJECT_NAME@/$PKG/g" -e "s/@PROJECT_NAME_UPPER@/${PKG^^}/g" \
    "$V/share/$1/resource/$1__visibility_control.h.in" > "$B/$1/$PKG/msg/$1__visibility_control.h"
}
# 3. the generators (C structs, Fast DDS C serialization, introspection, the C dispatch, Python)
for g in rosidl_generator_c rosidl_typesupport_fastrtps_c rosidl_typesupport_introspection_c; do
  gen_args $g
  run_py "$V/lib/$g/$g" --generator-arguments-file "$B/$g.json"
done
visibility rosidl_generator_c
visibility rosidl_typesupport_fastrtps_c
visibility rosidl_typesupport_introspection_c
gen_args rosidl_typesupport_c
run_py "$V/lib/rosidl_typesupport_c/rosidl_typesupport_c" --generator-arguments-file "$B/rosidl_typesupport_c.json" \
  --typesupports rosidl_typesupport_fastrtps_c rosidl_typesupport_introspection_c
gen_args rosidl_generator_py
run_py "$V/lib/rosidl_generator_py/rosidl_generator_py" --generator-arguments-file "$B/rosidl_generator_py.json" \
  --typesupport-impls "rosidl_typesupport_c"

# 4. compile (the include dirs and defines of the wheels' CMake targets)
inc=(-I"$B/rosidl_generator_c" -I"$B/rosidl_typesupport_fastrtps_c" -I"$B/rosidl_typesupport_introspection_c"
     -I"$B/rosidl_generator_py")
for d in rosidl_runtime_c rosidl_typesupport_interface rosidl_typesupport_c rosidl_typesupport_fastrtps_c \
         rosidl_typesupport_fastrtps_cpp rosidl_typesupport_introspection_c rosidl_runtime_cpp rcutils \
         rcpputils rmw fastcdr rosidl_dynamic_typesupport; do
  inc+=(-I"$V/include/$d")
done
inc+=(-I"$V/include")   # fastcdr/, fastrtps/, fastdds/ sit at the top
CFLAGS=(-O2 -fPIC -Wall -Wextra -std=c11 "${inc[@]}")
CXXFLAGS=(-O2 -fPIC -Wall -Wextra -std=c++17 "${inc[@]}")
L="$OUT/lib"
LDPY=(-shared -L"$L" -L"$V/lib" -Wl,-rpath,'$ORIGIN')   # Python symbols come from the interpreter
LDFLAGS=("${LDPY[@]}" -Wl,--no-undefined)
msgsrc="$B/rosidl_generator_c/$PKG/msg/detail"
gcc "${CFLAGS[@]}" -DROSIDL_GENERATOR_C_BUILDING_DLL_$PKG "${LDFLAGS[@]}" \
  "$msgsrc"/sample__functions.c "$msgsrc"/sample__type_support.c "$msgsrc"/sample__description.c \
  -o "$L/lib${PKG}__rosidl_generator_c.so" -lrosidl_runtime_c -lrcutils
g++ "${CXXFLAGS[@]}" -DROSIDL_TYPESUPPORT_FASTRTPS_C_BUILDING_DLL_$PKG "${LDFLAGS[@]}" \
  "$B/rosidl_typesupport_fastrtps_c/$PKG/msg/detail/sample__type_support_c.cpp" \
  -o "$L/lib${PKG}__rosidl_typesupport_fastrtps_c.so" -l${PKG}__rosidl_generator_c \
  -lrosidl_typesupport_fastrtps_c -lrosidl_runtime_c -lfastcdr -lrmw -lrcutils
gcc "${CFLAGS[@]}" -DROSIDL_TYPESUPPORT_INTROSPECTION_C_BUILDING_DLL_$PKG "${LDFLAGS[@]}" \
  "$B/rosidl_typesupport_introspection_c/$PKG/msg/detail/sample__type_support.c" \
  -o "$L/lib${PKG}__rosidl_typesupport_introspection_c.so" -l${PKG}__rosidl_generator_c -lrosidl_typesupport_introspection_c \
  -lrosidl_runtime_c -lrcutils
g++ "${CXXFLAGS[@]}" -DROSIDL_GENERATOR_C_BUILDING_DLL_$PKG "${LDFLAGS[@]}" \
  "$B/rosidl_typesupport_c/$PKG/msg/sample__type_support.cpp" \
  -o "$L/lib${PKG}__rosidl_typesupport_c.so" -l${PKG}__rosidl_generator_c \
  -lrosidl_typesupport_c -lrosidl_runtime_c -lrcpputils -lrcutils
pysrc="$B/rosidl_generator_py/$PKG"
gcc "${CFLAGS[@]}" -I"$PYINC" -I"$NPINC" "${LDPY[@]}" "$pysrc/msg/_sample_s.c" \
  -o "$L/lib${PKG}__rosidl_generator_py.so" -l${PKG}__rosidl_generator_c -l${PKG}__rosidl_typesupport_c \
  -lrosidl_runtime_c -lrcutils
gcc "${CFLAGS[@]}" -I"$PYINC" -I"$NPINC" -shared -L"$L" -L"$V/lib" -Wl,-rpath,'$ORIGIN/../../lib' \
  "$pysrc/_${PKG}_s.ep.rosidl_typesupport_c.c" \
  -o "$OUT/python/$PKG/${PKG}_s__rosidl_typesupport_c$EXT" -l${PKG}__rosidl_generator_py \
  -l${PKG}__rosidl_generator_c -l${PKG}__rosidl_typesupport_c -lrosidl_runtime_c -lrcutils

# 5. the Python package
cp "$pysrc/__init__.py" "$OUT/python/$PKG/" 2>/dev/null || : > "$OUT/python/$PKG/__init__.py"
cp "$pysrc/msg/__init__.py" "$pysrc/msg/_sample.py" "$OUT/python/$PKG/msg/"
echo "built $PKG into $OUT (lib/, python/)"
