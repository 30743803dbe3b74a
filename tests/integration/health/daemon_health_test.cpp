// End to end: the built alignd replays a synthetic flight (rendered by the
// built alignd-simulate) and serves its health socket; the tests talk to it
// over the real Unix socket and through the built alignctl.
#include <sys/socket.h>
#include <sys/un.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/integration/health/daemon_support.h"

namespace alignd {
namespace {

using nlohmann::json;
using test::Daemon;
using test::Flight;
using test::LineClient;
using TempDir = test::SocketTempDir;

class DaemonHealthTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    shared_ = new TempDir();
    std::string log;
    rendered_ = new Flight(test::renderFlight(shared_->path(), log));
    renderLog_ = new std::string(log);
  }
  static void TearDownTestSuite() {
    delete rendered_;
    delete renderLog_;
    delete shared_;
  }
  void SetUp() override {
    ASSERT_FALSE(rendered_->calibration.empty()) << "alignd-simulate failed:\n" << *renderLog_;
  }

  // A long flight (the test ends it with SIGTERM), paced at `rate` FPS.
  std::unique_ptr<Daemon> startDaemon(int frames = 2000, const std::string& rate = "20",
                                      std::vector<std::string> extra = {"--altitude", "80"}) {
    const Flight f = test::cycledFlight(*rendered_, dir_.path() / "flight", frames);
    extra.push_back("--rate");
    extra.push_back(rate);
    auto d = std::make_unique<Daemon>(dir_.path(), f, extra);
    EXPECT_GT(d->pid(), 0);
    EXPECT_TRUE(d->waitForSocket()) << d->stderrText();
    return d;
  }

  test::CommandResult alignctl(const std::vector<std::string>& args, const Daemon& d) {
    std::vector<std::string> argv = {test::builtBinary("tools/alignctl/alignctl").string(),
                                     "--socket", d.socket().string()};
    argv.insert(argv.end(), args.begin(), args.end());
    return test::run(argv, dir_.path());
  }

  static std::uint64_t written(const json& doc) {
    return doc["storage"]["sets_written"].get<std::uint64_t>();
  }
  static std::uint64_t made(const json& doc) { return doc["pairs"]["made"].get<std::uint64_t>(); }

  TempDir dir_;
  static TempDir* shared_;
  static Flight* rendered_;
  static std::string* renderLog_;
};

TempDir* DaemonHealthTest::shared_ = nullptr;
Flight* DaemonHealthTest::rendered_ = nullptr;
std::string* DaemonHealthTest::renderLog_ = nullptr;

TEST_F(DaemonHealthTest, StatusDocumentHasEveryFieldWithSaneValues) {
  auto d = startDaemon();
  auto doc = d->statusWhen([](const json& j) { return made(j) >= 5 && written(j) >= 5; });
  ASSERT_TRUE(doc.has_value()) << d->stderrText();
  const json& s = *doc;
  EXPECT_EQ(s["version"], 1);
  EXPECT_EQ(s["state"], "running") << s.dump();
  EXPECT_TRUE(s["reasons"].is_array());
  EXPECT_TRUE(s["reasons"].empty()) << s["reasons"].dump();
  EXPECT_GT(s["uptime_s"].get<double>(), 0.0);

  ASSERT_EQ(s["cameras"].size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    const json& c = s["cameras"][i];
    EXPECT_EQ(c["index"], i);
    EXPECT_EQ(c["source"],
              "replay:" + (dir_.path() / "flight" / ("cam" + std::to_string(i))).string());
    EXPECT_EQ(c["connected"], true);
    EXPECT_GE(c["frames"].get<std::uint64_t>(), made(s));
    // Paced at 20 FPS: a rate, not a speed requirement (0 < rate < 10x).
    EXPECT_GT(c["rate_hz"].get<double>(), 0.0);
    EXPECT_LT(c["rate_hz"].get<double>(), 200.0);
    for (const char* cause : {"no_buffer", "queue_full", "unmatched", "not_ok"}) {
      EXPECT_EQ(c["dropped"][cause], 0) << cause;
    }
    EXPECT_GE(c["last_frame_age_s"].get<double>(), 0.0);
  }
  EXPECT_EQ(s["pairs"]["unmatched"], 0);
  EXPECT_GE(s["pairs"]["aligned"].get<std::uint64_t>(), written(s));
  ASSERT_EQ(s["queues"].size(), 5u);  // 2 capture, pairing->align, align->quality, quality->write
  for (const json& q : s["queues"]) {
    EXPECT_TRUE(q["name"].is_string());
    EXPECT_LE(q["depth"].get<int>(), q["capacity"].get<int>());
    EXPECT_EQ(q["dropped"], 0);
  }
  EXPECT_GT(s["align_ms"]["p50"].get<double>(), 0.0);
  EXPECT_GE(s["align_ms"]["p99"].get<double>(), s["align_ms"]["p50"].get<double>());
  EXPECT_GT(s["latency_ms"]["p50"].get<double>(), 0.0);
  EXPECT_GE(s["latency_ms"]["p99"].get<double>(), s["latency_ms"]["p50"].get<double>());
  // --altitude 80: d = f·B/Z, and back.
  EXPECT_EQ(s["disparity"]["source"], "altitude");
  EXPECT_GT(s["disparity"]["px"].get<double>(), 1.0);
  EXPECT_NEAR(s["disparity"]["altitude_m"].get<double>(), 80.0, 1e-6);
  // Per-set SSIM (on by default, at 1/2 scale): every written set was scored.
  ASSERT_TRUE(s["quality"].is_object()) << s.dump();
  EXPECT_EQ(s["quality"]["scale"], 2);
  EXPECT_GE(s["quality"]["scored"].get<std::uint64_t>(), written(s));
  EXPECT_GT(s["quality"]["window"].get<int>(), 0);
  EXPECT_GE(s["quality"]["mean"].get<double>(), s["quality"]["min"].get<double>());
  EXPECT_TRUE(s["disparity"]["tracker"].is_null());  // not in mode auto
  const std::filesystem::path session = s["storage"]["session"].get<std::string>();
  EXPECT_TRUE(std::filesystem::is_directory(session)) << session;
  EXPECT_EQ(session.parent_path(), d->outRoot());
  EXPECT_EQ(s["storage"]["recording"], "on");
  EXPECT_GT(s["storage"]["bytes_written"].get<std::uint64_t>(), 0u);
  EXPECT_GT(s["storage"]["free_bytes"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(s["storage"]["write_errors"], 0);
  EXPECT_GE(s["health"]["requests"].get<int>(), 1);

  // alignctl: the human view and the raw document.
  auto view = alignctl({"status"}, *d);
  EXPECT_EQ(view.code, 0) << view.err;
  EXPECT_NE(view.out.find("alignd: running"), std::string::npos) << view.out;
  EXPECT_NE(view.out.find("disparity:"), std::string::npos) << view.out;
  auto raw = alignctl({"--json", "status"}, *d);
  EXPECT_EQ(raw.code, 0) << raw.err;
  const json parsed = json::parse(raw.out, nullptr, false);
  ASSERT_FALSE(parsed.is_discarded()) << raw.out;
  EXPECT_EQ(parsed["state"], "running");
  EXPECT_GE(made(parsed), made(s));

  // SIGTERM drains and closes the session: every set written is in the index
  // and on disk, and the summary agrees.
  EXPECT_EQ(d->terminate(), 0) << d->stderrText();
  EXPECT_FALSE(std::filesystem::exists(d->socket()));
  const auto rows = test::readIndex(session);
  EXPECT_GE(rows.size(), written(parsed));
  EXPECT_EQ(test::countFiles(session / "cam0"), rows.size());
  EXPECT_EQ(test::countFiles(session / "cam1"), rows.size());
  EXPECT_NE(d->stdoutText().find(std::to_string(rows.size()) + " written"), std::string::npos)
      << d->stdoutText();
}

TEST_F(DaemonHealthTest, ControlCommandsTakeEffect) {
  auto d = startDaemon();
  ASSERT_TRUE(d->statusWhen([](const json& j) { return written(j) >= 2; }));

  // set disparity: the status shows it in use, and the frames written after
  // the swap carry it in the index.
  auto r = alignctl({"set", "disparity", "12.5"}, *d);
  ASSERT_EQ(r.code, 0) << r.err;
  auto doc = d->statusWhen([](const json& j) {
    return std::fabs(j["disparity"]["px"].get<double>() - 12.5) < 1e-9 &&
           j["disparity"]["source"] == "control";
  });
  ASSERT_TRUE(doc.has_value());
  // The status shows the new maps when the align stage swaps them in; sets
  // aligned before that are still on their way to the writer (as many as the
  // aligned pool holds, however slow the machine): wait for the index to
  // reach the swap, then every row from its first `control` one on has it.
  const std::filesystem::path session = (*doc)["storage"]["session"].get<std::string>();
  std::vector<std::map<std::string, std::string>> rows;
  ASSERT_TRUE(d->statusWhen([&](const json&) {
    rows = test::readIndex(session);
    return rows.size() >= 2 && rows.back()["disparity_source"] == "control";
  }));
  std::size_t first = 0;
  while (first < rows.size() && rows[first]["disparity_source"] != "control") ++first;
  ASSERT_GE(first, 1u) << "sets written before the command carry the old disparity";
  for (std::size_t i = first; i < rows.size(); ++i) {
    EXPECT_NEAR(std::stod(rows[i]["disparity_px"]), 12.5, 1e-3) << "row " << i;
    EXPECT_EQ(rows[i]["disparity_source"], "control") << "row " << i;
  }
  EXPECT_GT(std::fabs(std::stod(rows.front()["disparity_px"]) - 12.5), 1.0);

  // set altitude: d = f·B/Z, reported back as the altitude.
  r = alignctl({"set", "altitude", "40"}, *d);
  ASSERT_EQ(r.code, 0) << r.err;
  doc = d->statusWhen([](const json& j) {
    return j["disparity"]["source"] == "altitude" &&
           std::fabs(j["disparity"]["altitude_m"].get<double>() - 40.0) < 1e-6;
  });
  ASSERT_TRUE(doc.has_value());
  EXPECT_GT((*doc)["disparity"]["px"].get<double>(), 12.5);

  // A refused value: non-zero exit, the daemon's reason, nothing changed.
  r = alignctl({"set", "disparity", "5000"}, *d);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("within +-1000"), std::string::npos) << r.err;

  // record pause: the pipeline flows on, nothing more is stored.
  r = alignctl({"record", "pause"}, *d);
  ASSERT_EQ(r.code, 0) << r.err;
  doc = d->status();
  ASSERT_TRUE(doc.has_value());
  EXPECT_EQ((*doc)["storage"]["recording"], "paused");
  const std::uint64_t w1 = written(*doc);
  const std::uint64_t notStored = (*doc)["storage"]["sets_not_stored"].get<std::uint64_t>();
  doc = d->statusWhen([&](const json& j) {
    return j["storage"]["sets_not_stored"].get<std::uint64_t>() >= notStored + 4;
  });
  ASSERT_TRUE(doc.has_value());
  const std::uint64_t w2 = written(*doc);
  EXPECT_LE(w2, w1 + 1) << "at most the set being written when the pause arrived";
  EXPECT_EQ((*doc)["state"], "running") << "a pause is not a stall";
  EXPECT_EQ(test::countFiles(session / "cam0"), w2);
  EXPECT_EQ(test::readIndex(session).size(), w2);

  r = alignctl({"record", "resume"}, *d);
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_TRUE(d->statusWhen([&](const json& j) { return written(j) >= w2 + 2; }));

  // session new: a new directory takes the next sets.
  r = alignctl({"session", "new"}, *d);
  ASSERT_EQ(r.code, 0) << r.err;
  doc = d->statusWhen([&](const json& j) {
    return j["storage"]["session"].get<std::string>() != session.string();
  });
  ASSERT_TRUE(doc.has_value());
  const std::filesystem::path second = (*doc)["storage"]["session"].get<std::string>();
  ASSERT_TRUE(d->statusWhen(
      [&](const json& j) { return test::readIndex(second).size() >= 2 && written(j) > 0; }));
  EXPECT_EQ(d->terminate(), 0) << d->stderrText();
  EXPECT_EQ(test::countFiles(second / "cam0"), test::readIndex(second).size());
  // The new session says how it was made, like the first.
  EXPECT_TRUE(std::filesystem::exists(second / "provenance.json"));
  EXPECT_TRUE(std::filesystem::exists(session / "provenance.json"));
}

TEST_F(DaemonHealthTest, AbuseCostsOnlyTheAbusersTheirConnections) {
  auto d = startDaemon();
  ASSERT_TRUE(d->statusWhen([](const json& j) { return written(j) >= 2; }));
  const std::uint64_t before = made(*d->status());

  // 64 clients at once; the first 32 are served, the rest told why.
  std::vector<LineClient> crowd(64);
  for (auto& c : crowd) ASSERT_EQ(c.connect(d->socket()), 0);
  for (auto& c : crowd) c.request("status");  // a turned-away one may see EPIPE
  int served = 0;
  int turnedAway = 0;
  for (auto& c : crowd) {
    auto r = c.readJson();
    ASSERT_TRUE(r.has_value());
    if (r->contains("state")) {
      ++served;
    } else if ((*r)["error"] == "too many clients (32)") {
      ++turnedAway;
    }
  }
  EXPECT_EQ(served, 32);
  EXPECT_EQ(turnedAway, 32);
  for (auto& c : crowd) c.close();
  ASSERT_TRUE(d->statusWhen([](const json& j) {
    return j.contains("health") && j["health"]["clients"].get<int>() == 1;
  }));
  // A client that never reads, filling its socket with requests.
  LineClient deaf;
  ASSERT_EQ(deaf.connect(d->socket()), 0);
  for (int i = 0; i < 20'000 && deaf.request("status"); ++i) {
  }
  // A 1 MiB line without a newline: an error reply, then the connection closes.
  LineClient big;
  ASSERT_EQ(big.connect(d->socket()), 0);
  EXPECT_FALSE(big.sendAll(std::string(1 << 20, 'a')));
  auto reply = big.readJson();
  ASSERT_TRUE(reply.has_value());
  EXPECT_EQ((*reply)["ok"], false);
  EXPECT_EQ((*reply)["error"], "request too long (limit 4096 bytes)");
  EXPECT_TRUE(big.closedByPeer());
  // Garbage bytes: error replies, the connection stays usable.
  LineClient junk;
  ASSERT_EQ(junk.connect(d->socket()), 0);
  std::mt19937 rng(7);
  for (int i = 0; i < 50; ++i) {
    std::string bytes(1 + rng() % 200, '\0');
    for (auto& ch : bytes) {
      ch = static_cast<char>(rng());
      if (ch == '\n') ch = ' ';
    }
    ASSERT_TRUE(junk.request(bytes));
    auto r = junk.readJson();
    ASSERT_TRUE(r.has_value()) << i;
    EXPECT_EQ((*r)["ok"], false);
  }

  // The daemon kept aligning and the socket keeps answering.
  auto doc = d->statusWhen([&](const json& j) { return made(j) >= before + 10; });
  ASSERT_TRUE(doc.has_value()) << d->stderrText();
  EXPECT_EQ((*doc)["state"], "running") << (*doc)["reasons"].dump();
  EXPECT_EQ((*doc)["health"]["clients_rejected"].get<int>(), 32);
  EXPECT_EQ((*doc)["health"]["clients_dropped"].get<int>(), 1) << "the client that never reads";
  for (const json& c : (*doc)["cameras"]) EXPECT_EQ(c["dropped"]["queue_full"], 0);
  auto view = alignctl({"status"}, *d);
  EXPECT_EQ(view.code, 0) << view.err;
  EXPECT_EQ(d->terminate(), 0) << d->stderrText();
}

// The process's own cost, against a replay as fast as it goes: the writer
// thread's CPU time stands still while recording is paused (the replay
// threads' grows: the pipeline goes on) and grows once it writes again; the
// RSS is the one the kernel shows for the process.
TEST_F(DaemonHealthTest, ProcessCostShowsANamedThreadsCpuGrowWhenItWorks) {
  const Flight f = test::cycledFlight(*rendered_, dir_.path() / "flight", 200);
  Daemon d(dir_.path(), f, {"--altitude", "80", "--fast", "--loop", "100000"});
  ASSERT_TRUE(d.waitForSocket()) << d.stderrText();
  ASSERT_TRUE(d.request("record pause").has_value());
  ASSERT_TRUE(d.statusWhen([](const json& j) {
    return j["storage"]["sets_not_stored"].get<std::uint64_t>() >= 20;
  })) << d.stderrText();

  auto threadCpu = [](const json& doc, const std::string& name) {
    double cpu = -1.0;
    for (const json& t : doc["process"]["threads"]) {
      if (t["name"] == name) cpu = std::max(cpu, 0.0) + t["cpu_s"].get<double>();
    }
    return cpu;  // -1: no such thread
  };
  // Two samples further apart than the meter's 1 s interval.
  auto window = [&](json& first, json& second) {
    auto a = d.status();
    std::this_thread::sleep_for(std::chrono::milliseconds(2500));
    auto b = d.status();
    ASSERT_TRUE(a.has_value() && b.has_value());
    first = *a;
    second = *b;
  };
  json p1, p2;
  window(p1, p2);
  ASSERT_TRUE(p2["process"].is_object()) << p2.dump();
  ASSERT_FALSE(p2["process"].contains("error")) << p2["process"].dump();
  for (const char* name : {"alignd-pairing", "alignd-align", "alignd-quality", "alignd-writer",
                           "alignd-health", "alignd-replay", "alignd-maps"}) {
    EXPECT_GE(threadCpu(p2, name), 0.0) << name << " missing: " << p2["process"].dump();
  }
  EXPECT_GE(p2["process"]["window_s"].get<double>(), 1.0);
  EXPECT_GT(p2["process"]["cpu_percent"].get<double>(), 5.0);
  EXPECT_GT(p2["process"]["cpu_s"].get<double>(), p1["process"]["cpu_s"].get<double>());
  // The two replay threads (decoding the recording) are where this replay
  // spends its CPU; they go on while recording is paused.
  const double replayPaused = threadCpu(p2, "alignd-replay") - threadCpu(p1, "alignd-replay");
  const double writerPaused = threadCpu(p2, "alignd-writer") - threadCpu(p1, "alignd-writer");
  EXPECT_GT(replayPaused, 0.1) << "the pipeline goes on while recording is paused";
  // The RSS as the kernel reports it for the process, read here at once.
  std::ifstream statusFile("/proc/" + std::to_string(d.pid()) + "/status");
  std::string line;
  double vmRssBytes = 0.0;
  while (std::getline(statusFile, line)) {
    if (line.rfind("VmRSS:", 0) == 0) vmRssBytes = std::stod(line.substr(6)) * 1024.0;
  }
  const auto now = d.request("status");
  ASSERT_TRUE(now.has_value());
  ASSERT_GT(vmRssBytes, 0.0);
  EXPECT_NEAR((*now)["process"]["rss_bytes"].get<double>(), vmRssBytes, 0.25 * vmRssBytes);

  const std::uint64_t writtenBefore = written(p2);
  ASSERT_TRUE(d.request("record resume").has_value());
  ASSERT_TRUE(d.statusWhen([&](const json& j) { return written(j) >= writtenBefore + 20; }));
  json r1, r2;
  window(r1, r2);
  const double writerRecording = threadCpu(r2, "alignd-writer") - threadCpu(r1, "alignd-writer");
  EXPECT_GE(writerRecording, 0.03) << "the writer works: " << r2["process"].dump();
  EXPECT_GT(writerRecording, 3.0 * writerPaused)
      << "paused " << writerPaused << " s, recording " << writerRecording << " s";
  double writerPercent = 0.0;
  for (const json& t : r2["process"]["threads"]) {
    if (t["name"] == "alignd-writer") writerPercent = t["cpu_percent"].get<double>();
  }
  EXPECT_GT(writerPercent, 1.0);

  auto view = alignctl({"status"}, d);
  EXPECT_EQ(view.code, 0) << view.err;
  EXPECT_NE(view.out.find("process:   cpu "), std::string::npos) << view.out;
  EXPECT_NE(view.out.find("alignd-writer"), std::string::npos) << view.out;
  EXPECT_EQ(d.terminate(), 0) << d.stderrText();
  std::printf(
      "writer CPU over %.1f s: paused %.3f s, recording %.3f s (%.1f %%); replay threads while "
      "paused %.3f s\n",
      r2["process"]["window_s"].get<double>(), writerPaused, writerRecording, writerPercent,
      replayPaused);
}

TEST_F(DaemonHealthTest, MalformedRequestsGetErrorReplies) {
  auto d = startDaemon();
  LineClient c;
  ASSERT_EQ(c.connect(d->socket()), 0);
  for (const char* req : {"set altitude -3", "set altitude 0", "set disparity abc", "reboot"}) {
    ASSERT_TRUE(c.request(req));
    auto r = c.readJson();
    ASSERT_TRUE(r.has_value()) << req;
    EXPECT_EQ((*r)["ok"], false) << req;
    EXPECT_TRUE((*r)["error"].is_string()) << req;
  }
  auto r = alignctl({"set", "altitude", "-3"}, *d);
  EXPECT_EQ(r.code, 2) << "refused by alignctl's own check";
  EXPECT_EQ(d->terminate(), 0) << d->stderrText();
}

TEST_F(DaemonHealthTest, AlignctlSaysClearlyWhenTheDaemonIsNotReachable) {
  const auto missing = dir_.path() / "nobody" / "alignd.sock";
  auto r = test::run({test::builtBinary("tools/alignctl/alignctl").string(), "--socket",
                      missing.string(), "status"},
                     dir_.path());
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find(missing.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("is alignd running?"), std::string::npos) << r.err;

  // A socket file nobody listens on (a daemon that died).
  const auto stale = dir_.path() / "stale.sock";
  {
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, stale.c_str(), sizeof(addr.sun_path) - 1);
    ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    close(fd);
  }
  r = test::run({test::builtBinary("tools/alignctl/alignctl").string(), "--socket", stale.string(),
                 "set", "altitude", "80"},
                dir_.path());
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("ECONNREFUSED"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("not running"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace alignd
