# Benchmarks (Google Benchmark). Never registered with ctest: speed is measured
# here, on purpose, by a person or tools/bench-e2e, never asserted by a test.
# BENCHMARKS.md at the top of the tree holds the latest figures and commands.
find_package(benchmark REQUIRED)

# Shared setup: the reference rig, rendered ground images, allocator settings,
# and a main() that understands --malloc=default|retain.
add_library(alignd_bench_common STATIC bench_common.cpp)
target_link_libraries(alignd_bench_common PUBLIC alignd::align alignd::sim benchmark::benchmark
                      opencv_core opencv_imgproc)
alignd_set_warnings(alignd_bench_common)

# Alignment: the published path, the fused path (cv::remap and the fast kernel),
# single remaps at both depths, a memcpy floor, fresh vs pre-faulted buffers,
# map building, disparity estimation and quality scoring.
add_executable(bench_align bench_align.cpp)
target_link_libraries(bench_align PRIVATE alignd_bench_common alignd::remap alignd::tracking)
alignd_set_warnings(bench_align)

# Storage: one frame per format through SessionWriter, bytes per frame.
add_executable(bench_storage bench_storage.cpp)
target_link_libraries(bench_storage PRIVATE alignd_bench_common alignd::storage)
alignd_set_warnings(bench_storage)

# MAVLink telemetry: parser throughput (datagrams, serial pieces), into the
# pose history, a pose lookup, and the UDP transport thread's CPU per packet.
add_executable(bench_mavlink bench_mavlink.cpp)
target_link_libraries(bench_mavlink PRIVATE alignd::telemetry benchmark::benchmark)
alignd_set_warnings(bench_mavlink)
