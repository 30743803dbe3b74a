#include "tests/support/paths.h"

namespace alignd::test {
const char* sourceDir() {
  return ALIGND_TEST_SOURCE_DIR;
}
const char* binaryDir() {
  return ALIGND_TEST_BINARY_DIR;
}
}  // namespace alignd::test
