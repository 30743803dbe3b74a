# systemd integration: the unit, the sysusers.d and tmpfiles.d entries, and the
# example config. The unit's paths follow the install prefix (for the usual
# /usr prefix the installed unit is the source file as it is).
set(ALIGND_UNIT_DIR "lib/systemd/system" CACHE STRING "Where the unit is installed (relative to the prefix)")
set(ALIGND_SYSUSERS_DIR "lib/sysusers.d" CACHE STRING "Where the sysusers.d entry is installed")
set(ALIGND_TMPFILES_DIR "lib/tmpfiles.d" CACHE STRING "Where the tmpfiles.d entry is installed")

file(READ ${CMAKE_CURRENT_SOURCE_DIR}/alignd.service ALIGND_UNIT_TEXT)
string(REPLACE "/usr/bin/alignd" "${CMAKE_INSTALL_FULL_BINDIR}/alignd" ALIGND_UNIT_TEXT
       "${ALIGND_UNIT_TEXT}")
string(REPLACE "/etc/alignd/alignd.yaml" "${CMAKE_INSTALL_FULL_SYSCONFDIR}/alignd/alignd.yaml"
       ALIGND_UNIT_TEXT "${ALIGND_UNIT_TEXT}")
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/alignd.service CONTENT "${ALIGND_UNIT_TEXT}"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
             ${CMAKE_CURRENT_SOURCE_DIR}/alignd.service)

install(FILES ${CMAKE_CURRENT_BINARY_DIR}/alignd.service DESTINATION ${ALIGND_UNIT_DIR})
# sysusers.d and tmpfiles.d only read files named *.conf.
install(FILES alignd.sysusers DESTINATION ${ALIGND_SYSUSERS_DIR} RENAME alignd.conf)
install(FILES alignd.tmpfiles DESTINATION ${ALIGND_TMPFILES_DIR} RENAME alignd.conf)
if(EXISTS ${PROJECT_SOURCE_DIR}/config/alignd.yaml)
  install(FILES ${PROJECT_SOURCE_DIR}/config/alignd.yaml
          DESTINATION ${CMAKE_INSTALL_FULL_SYSCONFDIR}/alignd)
endif()
