# Cross build for arm64 (aarch64) Linux with Debian's cross toolchain
# (crossbuild-essential-arm64) against an arm64 sysroot; tools/cross-build makes
# the sysroot and drives the whole build.
#
#   cmake -S . -B build/arm64 -G Ninja \
#     -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64-linux-gnu.cmake \
#     -DALIGND_SYSROOT=build/arm64/sysroot
#
# Without ALIGND_SYSROOT the :arm64 multiarch packages installed on the build
# machine (/usr/lib/aarch64-linux-gnu) are used instead.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(ALIGND_CROSS_TRIPLET aarch64-linux-gnu)

set(CMAKE_C_COMPILER ${ALIGND_CROSS_TRIPLET}-gcc)
set(CMAKE_CXX_COMPILER ${ALIGND_CROSS_TRIPLET}-g++)
set(CMAKE_LIBRARY_ARCHITECTURE ${ALIGND_CROSS_TRIPLET})

# Toolchain files are read again for try_compile projects: pass the sysroot on.
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES ALIGND_SYSROOT)
if(NOT ALIGND_SYSROOT AND DEFINED ENV{ALIGND_SYSROOT})
  set(ALIGND_SYSROOT "$ENV{ALIGND_SYSROOT}")
endif()

if(ALIGND_SYSROOT)
  get_filename_component(ALIGND_SYSROOT "${ALIGND_SYSROOT}" ABSOLUTE)
  if(NOT EXISTS "${ALIGND_SYSROOT}/usr/lib/${ALIGND_CROSS_TRIPLET}")
    message(FATAL_ERROR "ALIGND_SYSROOT=${ALIGND_SYSROOT}: no usr/lib/${ALIGND_CROSS_TRIPLET} in it "
                        "(make it with tools/cross-build)")
  endif()
  set(CMAKE_SYSROOT "${ALIGND_SYSROOT}")
  set(CMAKE_FIND_ROOT_PATH "${ALIGND_SYSROOT}")
  set(ENV{PKG_CONFIG_SYSROOT_DIR} "${ALIGND_SYSROOT}")
  set(ENV{PKG_CONFIG_LIBDIR}
      "${ALIGND_SYSROOT}/usr/lib/${ALIGND_CROSS_TRIPLET}/pkgconfig:${ALIGND_SYSROOT}/usr/share/pkgconfig")
  set(_alignd_qemu_root "${ALIGND_SYSROOT}")
else()
  set(ENV{PKG_CONFIG_LIBDIR}
      "/usr/lib/${ALIGND_CROSS_TRIPLET}/pkgconfig:/usr/share/pkgconfig")
  set(_alignd_qemu_root "/usr/${ALIGND_CROSS_TRIPLET}")
endif()
set(ENV{PKG_CONFIG_PATH} "")

# Programs run on the build machine; headers, libraries and packages come from
# the target.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

# Test programs (gtest discovery, ctest) run under qemu-user.
find_program(ALIGND_QEMU_AARCH64 NAMES qemu-aarch64-static qemu-aarch64)
if(ALIGND_QEMU_AARCH64)
  set(CMAKE_CROSSCOMPILING_EMULATOR "${ALIGND_QEMU_AARCH64};-L;${_alignd_qemu_root}")
endif()

# The Debian package is for arm64.
set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE arm64)
