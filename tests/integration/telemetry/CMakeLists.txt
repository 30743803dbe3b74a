# MAVLink against node-mavlink (npm), a peer written elsewhere: installed by
# `tools/install-deps test` into build/node-mavlink (package.json and its lock
# in node/). The tests skip where node or node-mavlink is missing.
find_program(ALIGND_NODE NAMES node nodejs)
if(NOT ALIGND_NODE)
  set(ALIGND_NODE "")
endif()
set(ALIGND_NODE_MODULES "${PROJECT_SOURCE_DIR}/build/node-mavlink/node_modules" CACHE PATH
    "node-mavlink for the telemetry tests (tools/install-deps test puts it there)")
alignd_add_gtest(test_telemetry_node_mavlink
  SOURCES node_mavlink_test.cpp
  LIBS alignd::telemetry alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration")
target_compile_definitions(test_telemetry_node_mavlink PRIVATE
  ALIGND_NODE="${ALIGND_NODE}" ALIGND_NODE_MODULES="${ALIGND_NODE_MODULES}")
