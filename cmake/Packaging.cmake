# Debian package through CPack: `cpack -G DEB` in a build directory configured
# with the default prefix /usr gives alignd_<version>_<arch>.deb with the
# binaries, the unit, the sysusers.d/tmpfiles.d entries, the example config as
# a conffile in /etc/alignd/ and the Depends computed by dpkg-shlibdeps.
# In a cross build (cmake/toolchain-aarch64-linux-gnu.cmake) the target's
# libraries are not in the dpkg database, so Depends comes from
# ALIGND_DEB_CROSS_DEPENDS (the same package names; tests/integration/package
# checks that list against what dpkg-shlibdeps finds for the native build).

# Documentation= in the unit points here; Debian wants a copyright file.
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES ${CMAKE_CURRENT_LIST_DIR}/debian/copyright DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES ${PROJECT_SOURCE_DIR}/config/calibration-example.yml
              ${PROJECT_SOURCE_DIR}/config/aravis-cameras.yaml
              ${PROJECT_SOURCE_DIR}/config/fake-gige.yaml
              ${PROJECT_SOURCE_DIR}/config/fake-gige-calibration.yml
              ${PROJECT_SOURCE_DIR}/config/v4l2-gpio.yaml
        DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples)

set(CPACK_PACKAGE_NAME alignd)
set(CPACK_PACKAGE_VENDOR "alignd")
set(CPACK_PACKAGE_CONTACT "alignd maintainers <alignd@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "${PROJECT_DESCRIPTION}")
set(CPACK_PACKAGE_DESCRIPTION
    "alignd grabs synchronised frames from the cameras of a multi-aperture payload, aligns them\n"
    "with fused rectification and disparity maps and writes them to storage; health and control\n"
    "on a Unix socket (alignctl), supervised by systemd.")
string(REPLACE ";" "" CPACK_PACKAGE_DESCRIPTION "${CPACK_PACKAGE_DESCRIPTION}")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX ${CMAKE_INSTALL_PREFIX})
set(CPACK_STRIP_FILES ON)
set(CPACK_GENERATOR DEB)

set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_HOMEPAGE "file:///usr/share/doc/alignd/README.md")
set(ALIGND_DEB_CROSS_DEPENDS
    "libaravis-0.8-0 (>= 0.8.26), libc6 (>= 2.35), libdeflate0 (>= 1.0), libfftw3-single3 (>= 3.3.10), libfmt9 (>= 9.1.0+ds1), libgcc-s1 (>= 3.4), libglib2.0-0 (>= 2.12.0), libgpiod2 (>= 1.5.1), libhwy1 (>= 0.16.0), libopencv-calib3d406 (>= 4.6.0+dfsg), libopencv-contrib406 (>= 4.6.0+dfsg), libopencv-core406 (>= 4.6.0+dfsg), libopencv-imgcodecs406 (>= 4.6.0+dfsg), libopencv-imgproc406 (>= 4.6.0+dfsg), libopencv-video406 (>= 4.6.0+dfsg), libopencv-videoio406 (>= 4.6.0+dfsg), libpng16-16 (>= 1.6.2-1), libspdlog1.10-fmt9, libstdc++6 (>= 12), libsystemd0, libyaml-cpp0.7 (>= 0.7.0), libzstd1 (>= 1.5.2)")
if(CMAKE_CROSSCOMPILING)
  set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS OFF)
  set(CPACK_DEBIAN_PACKAGE_DEPENDS "${ALIGND_DEB_CROSS_DEPENDS}")
else()
  set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
endif()
# systemd for sysusers/tmpfiles/the unit; adduser-free.
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "systemd")

# Maintainer scripts and the conffile list, with the installed paths.
set(ALIGND_DEB_SYSCONF_CONFIG "${CMAKE_INSTALL_FULL_SYSCONFDIR}/alignd/alignd.yaml")
# The unit's ExecStart and config path are fixed at configure time from the
# prefix: a package from another prefix would start nothing. cpack refuses it.
if(NOT CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  message(STATUS "Packaging: prefix ${CMAKE_INSTALL_PREFIX}, not /usr: `cpack -G DEB` will refuse; "
                 "configure with -DCMAKE_INSTALL_PREFIX=/usr for a Debian package")
  file(WRITE ${PROJECT_BINARY_DIR}/debian/refuse.cmake
       "message(FATAL_ERROR \"alignd: the Debian package needs CMAKE_INSTALL_PREFIX=/usr, this build "
       "directory has ${CMAKE_INSTALL_PREFIX} (reconfigure with -DCMAKE_INSTALL_PREFIX=/usr)\")\n")
  set(CPACK_PRE_BUILD_SCRIPTS ${PROJECT_BINARY_DIR}/debian/refuse.cmake)
endif()
set(ALIGND_DEB_UNIT_DIR "${ALIGND_UNIT_DIR}")
foreach(f conffiles postinst prerm postrm)
  configure_file(${CMAKE_CURRENT_LIST_DIR}/debian/${f}.in ${PROJECT_BINARY_DIR}/debian/${f} @ONLY)
endforeach()
file(CHMOD ${PROJECT_BINARY_DIR}/debian/postinst ${PROJECT_BINARY_DIR}/debian/prerm
     ${PROJECT_BINARY_DIR}/debian/postrm
     PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ
                 WORLD_EXECUTE)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${PROJECT_BINARY_DIR}/debian/conffiles ${PROJECT_BINARY_DIR}/debian/postinst
    ${PROJECT_BINARY_DIR}/debian/prerm ${PROJECT_BINARY_DIR}/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)

include(CPack)
