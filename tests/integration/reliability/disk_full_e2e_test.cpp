// Disk full end to end: the real alignd replay writes to a real 8 MiB tmpfs
// that a ballast file has nearly filled. The test watches it through the real
// health socket (the real alignctl --json): it enters storage_full, keeps
// pairing and aligning, counts the sets it could not store, leaves no partial
// file and an index that matches the files, and when the ballast is deleted it
// resumes writing by itself. The tmpfs is mounted in a mount namespace of the
// test's own (with a user namespace where mounting is not permitted: any user
// runs it); the test fails where neither can be entered.

#include <gtest/gtest.h>
#include <sys/mount.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "tests/integration/reliability/reliability_support.h"
#include "tests/support/private_mounts.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using test::TempDir;

// Before main, while the process has one thread (alignd and alignctl, its
// children, inherit the namespaces).
const std::string kPrivateMounts = test::enterPrivateMounts();

constexpr int kWidth = 640;
constexpr int kHeight = 512;
constexpr int kRendered = 24;
constexpr int kFrames = 100;  // cycled over the rendered ones
constexpr int kRateFps = 10;  // ~10 s of recording

// Mounts a tmpfs of `size` on construction, unmounts it on destruction.
class Tmpfs {
 public:
  Tmpfs(const fs::path& dir, const std::string& size) : dir_(dir) {
    const std::string opts = "size=" + size + ",mode=0755";
    if (::mount("tmpfs", dir.c_str(), "tmpfs", 0, opts.c_str()) == 0) {
      mounted_ = true;
    } else {
      error_ = std::strerror(errno);
    }
  }
  ~Tmpfs() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return mounted_; }
  const std::string& error() const { return error_; }

 private:
  fs::path dir_;
  bool mounted_ = false;
  std::string error_;
};

// A camera directory of kFrames symlinks cycling over the rendered frames.
fs::path cycled(const fs::path& rendered, const fs::path& to) {
  std::vector<fs::path> images;
  for (const auto& e : fs::directory_iterator(rendered)) {
    if (e.path().extension() == ".png") images.push_back(e.path());
  }
  std::sort(images.begin(), images.end());
  fs::create_directories(to);
  for (int i = 0; i < kFrames && !images.empty(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d.png", i);
    fs::create_symlink(images[static_cast<std::size_t>(i) % images.size()], to / name);
  }
  return to;
}

std::optional<json> queryStatus(const fs::path& socket) {
  const test::RunResult r = test::run(
      {test::binary("tools/alignctl/alignctl"), "--socket", socket.string(), "--json", "status"},
      std::chrono::seconds(20));
  if (r.code != 0) return std::nullopt;
  try {
    return json::parse(r.out);
  } catch (const json::exception&) {
    return std::nullopt;
  }
}

// Polls the status until pred holds; the matching document, or nullopt when
// the daemon ended first (or after a generous liveness limit).
template <typename Pred>
std::optional<json> statusWhen(test::Process& p, const fs::path& socket, Pred pred) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline && p.running()) {
    if (auto doc = queryStatus(socket); doc && pred(*doc)) return doc;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return std::nullopt;
}

std::uint64_t u64(const json& doc, const char* section, const char* key) {
  return doc.at(section).at(key).get<std::uint64_t>();
}

TEST(DiskFullEndToEnd, StorageFullIsReportedCountedAndLeftByItselfWhenSpaceIsFreed) {
  TempDir mnt("alignd-tmpfs");
  Tmpfs fsys(mnt.path(), "8m");
  if (!fsys.mounted()) {
    FAIL() << "cannot mount a tmpfs: " << fsys.error()
           << (kPrivateMounts.empty() ? "" : " (" + kPrivateMounts + ")");
  }
  const fs::path f = test::cachedFlight(
      {"--frames", std::to_string(kRendered), "--altitude", "80", "--width", std::to_string(kWidth),
       "--height", std::to_string(kHeight), "--supersample", "1", "--seed", "11"});
  TempDir work("alignd-full");
  const fs::path cam0 = cycled(f / "cam0", work / "cam0");
  const fs::path cam1 = cycled(f / "cam1", work / "cam1");

  // Ballast: leaves room for a few sets (a PGM set is 2 x 320 KiB).
  const fs::path ballast = mnt / "ballast";
  {
    std::ofstream b(ballast, std::ios::binary);
    const std::string mib(1 << 20, '\xa5');
    for (int i = 0; i < 6; ++i) b << mib;
    ASSERT_TRUE(b.good());
  }
  const fs::path out = mnt / "out";
  const fs::path socket = work / "alignd.sock";
  test::Process p;
  ASSERT_TRUE(p.start(
      {test::alignd(), "replay", "--calibration", (f / "calibration.yml").string(), "--camera",
       cam0.string(), "--camera", cam1.string(), "--out", out.string(), "--altitude", "80",
       "--rate", std::to_string(kRateFps), "--min-free-mb", "0", "--socket", socket.string()},
      work.path()));

  // Full: the state says so and sets are counted as not stored.
  const auto full = statusWhen(p, socket, [](const json& d) {
    return d.at("state") == "storage_full" && u64(d, "storage", "sets_not_stored") > 0;
  });
  ASSERT_TRUE(full) << "never reported storage_full\n" << p.err();
  const std::uint64_t writtenAtFull = u64(*full, "storage", "sets_written");
  EXPECT_GT(writtenAtFull, 0u) << "the ballast left room for a few sets";

  // While full, capture and alignment go on and every set is counted.
  const auto later = statusWhen(p, socket, [&](const json& d) {
    return d.at("pairs").at("made").get<std::uint64_t>() >=
               full->at("pairs").at("made").get<std::uint64_t>() + 5 &&
           u64(d, "storage", "sets_not_stored") > u64(*full, "storage", "sets_not_stored");
  });
  ASSERT_TRUE(later) << p.err();
  EXPECT_EQ(later->at("state"), "storage_full") << later->dump();
  EXPECT_EQ(u64(*later, "storage", "sets_written"), writtenAtFull) << "nothing fits while full";
  EXPECT_GT(later->at("pairs").at("aligned").get<std::uint64_t>(),
            full->at("pairs").at("aligned").get<std::uint64_t>());
  // No partial file under a final name while full.
  const fs::path session = later->at("storage").at("session").get<std::string>();
  ASSERT_TRUE(fs::is_directory(session)) << session;
  {
    const test::SessionCheck c = test::checkSession(session, kWidth, kHeight);
    EXPECT_EQ(c.rows, writtenAtFull);
    EXPECT_EQ(c.temporary, 0u) << "a failed set leaves no temporary file behind";
    EXPECT_EQ(c.unnamed, 0u) << "a failed set leaves none of its files under a final name";
  }

  // Space freed: writing resumes by itself.
  fs::remove(ballast);
  const auto resumed = statusWhen(p, socket, [&](const json& d) {
    // (The state may stay storage_full a while: health reports ENOSPC errors of
    // the last 10 s, and the space freed here fills again within seconds.)
    return u64(d, "storage", "sets_written") > writtenAtFull;
  });
  ASSERT_TRUE(resumed) << "writing did not resume after the ballast was deleted\n" << p.err();

  // A run that lost sets to write errors ends with exit code 1 (run.h).
  ASSERT_EQ(p.wait(std::chrono::minutes(2)), 1) << p.err();
  const std::string summary = p.out();
  // Every paired set was either written or counted as not stored.
  const test::SessionCheck c = test::checkSession(session, kWidth, kHeight);
  EXPECT_EQ(c.temporary, 0u);
  EXPECT_EQ(c.unnamed, 0u);
  EXPECT_GT(c.rows, writtenAtFull);
  unsigned long long paired = 0, aligned = 0, written = 0, notStored = 0;
  const auto pos = summary.find("sets: ");
  ASSERT_NE(pos, std::string::npos) << summary;
  ASSERT_EQ(std::sscanf(summary.c_str() + pos,
                        "sets: %llu paired, %llu aligned, %llu written, %llu not stored", &paired,
                        &aligned, &written, &notStored),
            4)
      << summary;
  EXPECT_EQ(paired, static_cast<unsigned long long>(kFrames)) << summary;
  EXPECT_EQ(written, c.rows) << summary;
  EXPECT_GT(notStored, 0u) << summary;
  EXPECT_EQ(written + notStored, aligned) << summary;
  EXPECT_NE(p.err().find("storage_full"), std::string::npos) << "the log names the state";
}

}  // namespace
}  // namespace alignd
