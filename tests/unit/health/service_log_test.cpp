#include "daemon/health/service_log.h"

#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <string>

#include <gtest/gtest.h>

namespace alignd {
namespace {

std::string streamIdOf(int fd) {
  struct stat st {};
  if (fstat(fd, &st) != 0) return "";
  return std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino);
}

class ServiceLogTest : public ::testing::Test {
 protected:
  void TearDown() override {
    unsetenv("JOURNAL_STREAM");
    setupLogging(LogTarget::kConsole);
  }
};

TEST_F(ServiceLogTest, TheJournalIsChosenOnlyWhenStderrIsTheStreamSystemdNamed) {
  unsetenv("JOURNAL_STREAM");
  EXPECT_FALSE(stderrIsJournal());
  EXPECT_EQ(setupLogging(LogTarget::kAuto), LogTarget::kConsole);

  // As systemd sets it when it connects stderr to the journal.
  const std::string id = streamIdOf(STDERR_FILENO);
  ASSERT_FALSE(id.empty());
  ASSERT_EQ(setenv("JOURNAL_STREAM", id.c_str(), 1), 0);
  EXPECT_TRUE(stderrIsJournal());
  EXPECT_EQ(setupLogging(LogTarget::kAuto), LogTarget::kJournal);
  EXPECT_EQ(reopenLogs(), LogTarget::kJournal);

  // Inherited by a child whose stderr is something else: not the journal.
  ASSERT_EQ(setenv("JOURNAL_STREAM", "1:2", 1), 0);
  EXPECT_FALSE(stderrIsJournal());
  EXPECT_EQ(reopenLogs(), LogTarget::kConsole);
  ASSERT_EQ(setenv("JOURNAL_STREAM", "garbage", 1), 0);
  EXPECT_FALSE(stderrIsJournal());
}

TEST_F(ServiceLogTest, AnExplicitTargetIsKept) {
  EXPECT_EQ(setupLogging(LogTarget::kConsole), LogTarget::kConsole);
  EXPECT_EQ(setupLogging(LogTarget::kJournal), LogTarget::kJournal);
  EXPECT_STREQ(toString(LogTarget::kJournal), "journal");
}

}  // namespace
}  // namespace alignd
