# alignd.service under a real systemd in a VM: run_service_vm_test.sh makes the
# package (cpack), a Debian 12 root with systemd and the package installed by
# apt-get, boots it under qemu (KVM where it works, TCG otherwise) and runs
# guest/service_checks.sh there (label service-vm; exit 77, a skip with the
# reason printed, without root, qemu, mmdebstrap or Debian's archive). The root
# and its disk image are cached in the build tree (service-vm-cache/), or in
# ALIGND_TEST_SERVICE_VM_CACHE (tools/test: outside the tree).
execute_process(COMMAND dpkg --print-architecture OUTPUT_VARIABLE alignd_svm_arch
                OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(alignd_svm_arch STREQUAL "amd64" AND NOT CMAKE_CROSSCOMPILING)
  add_test(NAME service_vm
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_service_vm_test.sh
                   --build-dir ${PROJECT_BINARY_DIR} --cpack ${CMAKE_CPACK_COMMAND}
                   --work-dir ${PROJECT_BINARY_DIR}/service-vm-cache
                   --mirror ${ALIGND_TEST_DEBIAN_MIRROR} --timeout 900)
  # The VM takes both cores (-smp 2); cpack of this build directory: one at a time.
  set_tests_properties(service_vm PROPERTIES LABELS "service-vm" SKIP_RETURN_CODE 77
                       TIMEOUT 1500 PROCESSORS 2 RESOURCE_LOCK alignd_package COST 300)
endif()
