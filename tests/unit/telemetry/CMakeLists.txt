# MAVLink parser, transport and .tlog reader; the pose history.
alignd_add_gtest(test_mavlink_parser
  SOURCES mavlink_parser_test.cpp
  LIBS alignd::driver_mavlink
  LABELS "unit")

# UDP and serial (a pseudo-terminal) transports on their thread, the .tlog reader.
alignd_add_gtest(test_mavlink_transport
  SOURCES mavlink_transport_test.cpp
  LIBS alignd::driver_mavlink util
  LABELS "unit;threads")

# The pose history: the boot-to-host clock, interpolation, lock-free readers
# while the writer runs (also under ThreadSanitizer).
alignd_add_gtest(test_pose_history
  SOURCES pose_history_test.cpp
  LIBS alignd::telemetry
  LABELS "unit;threads")

# The telemetry section of the health status: counters, rates, staleness.
alignd_add_gtest(test_telemetry_status
  SOURCES telemetry_status_test.cpp
  LIBS alignd::telemetry
  LABELS "unit")

# The height above the ground from a pose: source order, staleness, attitude.
alignd_add_gtest(test_ground_height
  SOURCES ground_height_test.cpp
  LIBS alignd::telemetry
  LABELS "unit")

# A set's pose from the history: degrees, yaw from north, staleness, the height above ground.
alignd_add_gtest(test_set_pose_lookup
  SOURCES set_pose_lookup_test.cpp
  LIBS alignd::telemetry
  LABELS "unit")
