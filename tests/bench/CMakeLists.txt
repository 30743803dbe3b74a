# benchmarks (Google Benchmark), never registered with ctest
