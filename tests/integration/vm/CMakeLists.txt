# vm_driver_test runs inside a small QEMU VM against the kernel's own vivid and
# gpio-sim drivers: run_vm_test.sh builds gpio-sim out of tree, makes the
# initramfs, boots Debian's kernel and reads the result line from the serial
# console (label integration; exit 77, a skip with the reason printed, where
# qemu or the kernel packages of packages.txt are missing). Built artefacts are
# cached in the build tree (vm-cache/<kernel version>/).
if(TARGET alignd_driver_v4l2 AND TARGET alignd_driver_gpio)
  # Not a ctest test by itself: it needs the VM's devices.
  add_executable(vm_driver_test vm_driver_test.cpp)
  target_link_libraries(vm_driver_test PRIVATE alignd::driver_v4l2 alignd::driver_gpio
                        alignd::core opencv_core GTest::gtest GTest::gtest_main)
  alignd_set_warnings(vm_driver_test)

  add_test(NAME vm_drivers
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_vm_test.sh
                   --binary $<TARGET_FILE:vm_driver_test>
                   --work-dir ${PROJECT_BINARY_DIR}/vm-cache --timeout 600)
  set_tests_properties(vm_drivers PROPERTIES LABELS "integration;vm" SKIP_RETURN_CODE 77
                       TIMEOUT 900 COST 40)
endif()

# The KVM fallback of vm_boot.sh (the boot helper of the VM tests), against a
# stand-in qemu: needs neither qemu nor a kernel.
add_test(NAME vm_boot_fallback COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/vm_boot_test.sh)
set_tests_properties(vm_boot_fallback PROPERTIES LABELS "integration;vm" TIMEOUT 120)
