# MAVLink parser, transport and .tlog reader; the pose history.
alignd_add_gtest(test_mavlink_parser
  SOURCES mavlink_parser_test.cpp
  LIBS alignd::driver_mavlink
  LABELS "unit")
