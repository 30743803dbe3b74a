#Fault injection for the tests(a slow storage device, ...) : decorators put in
#front of the part they slow or break, so that no stage carries a branch for
#them.Depends on what it decorates(storage's SetWriter) only.
add_library(alignd_faults STATIC fault_injection.cpp)
    add_library(alignd::faults ALIAS alignd_faults)
        target_link_libraries(alignd_faults PUBLIC alignd::storage)
            alignd_set_warnings(alignd_faults)
