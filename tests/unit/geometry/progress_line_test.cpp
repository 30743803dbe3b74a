// The tools' progress counter: off a terminal, one line every N steps and the
// last, no carriage return; on a terminal (a pseudo-terminal here), one line
// redrawn.
#include "tools/simulate/progress.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <cstdio>
#include <string>

namespace {

std::string readAll(std::FILE* f) {
  std::rewind(f);
  std::string s;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) s.append(buf, n);
  return s;
}

TEST(ProgressLine, OffATerminalPrintsALineEveryNStepsAndTheLast) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    alignd::sim::ProgressLine progress(f, 10);
    for (int i = 1; i <= 25; ++i) progress.step(i, 25, "frame %d/%d", i, 25);
  }
  EXPECT_EQ(readAll(f), "frame 1/25\nframe 10/25\nframe 20/25\nframe 25/25\n");
  std::fclose(f);
}

TEST(ProgressLine, OnATerminalRedrawsOneLine) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  std::FILE* tty = std::fopen(::ptsname(master), "w");
  ASSERT_NE(tty, nullptr);
  {
    alignd::sim::ProgressLine progress(tty, 10);
    for (int i = 1; i <= 3; ++i) progress.step(i, 3, "frame %d", i);
  }
  std::fclose(tty);
  std::string got;
  char buf[256];
  const int flags = ::fcntl(master, F_GETFL);
  ::fcntl(master, F_SETFL, flags | O_NONBLOCK);
  ssize_t n;
  while ((n = ::read(master, buf, sizeof buf)) > 0) got.append(buf, static_cast<std::size_t>(n));
  ::close(master);
  // The terminal turns the final "\n" into "\r\n".
  EXPECT_EQ(got, "\rframe 1\rframe 2\rframe 3\r\n");
}

}  // namespace
