#pragma once
// The source and build directories the tests were configured with. They are
// compiled into one small object (paths.cpp) instead of into every test file:
// a test's object then does not depend on where the tree lies, and the
// compiler cache (tools/test) serves it to another clone.
namespace alignd::test {
const char* sourceDir();
const char* binaryDir();
}  // namespace alignd::test

#define ALIGND_SOURCE_DIR (::alignd::test::sourceDir())
#define ALIGND_BINARY_DIR (::alignd::test::binaryDir())
