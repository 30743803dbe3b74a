// A real HealthServer on a socket in a temporary directory, driven by real
// clients; the pipeline is replaced by RecordingProvider (test_support.h).
#include "daemon/health/health_server.h"

#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "tests/integration/health/test_support.h"

namespace alignd {
namespace {

using test::LineClient;
using test::RecordingProvider;
using TempDir = test::SocketTempDir;

class HealthServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_FALSE(dir_.path().empty());
    options_.socketPath = dir_.path() / "alignd.sock";
  }

  std::unique_ptr<HealthServer> startServer() {
    auto server = std::make_unique<HealthServer>(options_, provider_);
    const Status s = server->start();
    EXPECT_TRUE(s.isOk()) << s.message();
    return s.isOk() ? std::move(server) : nullptr;
  }

  LineClient connected() {
    LineClient c;
    EXPECT_EQ(c.connect(options_.socketPath), 0);
    return c;
  }

  // Waits (bounded) until pred(counters) holds.
  template <typename Pred>
  bool eventually(HealthServer& server, Pred pred) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (pred(server.counters())) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return pred(server.counters());
  }

  TempDir dir_;
  HealthServerOptions options_;
  RecordingProvider provider_;
};

TEST_F(HealthServerTest, StatusAnswersTheProvidersDocumentWithTheServerCounters) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("status"));
  auto doc = c.readJson();
  ASSERT_TRUE(doc.has_value());
  nlohmann::json expected = RecordingProvider::exampleDocument();
  ASSERT_TRUE(doc->contains("health"));
  EXPECT_EQ((*doc)["health"]["clients"], 1);
  EXPECT_EQ((*doc)["health"]["requests"], 0);  // counted once answered
  doc->erase("health");
  EXPECT_EQ(*doc, expected);
  EXPECT_EQ(provider_.statusCalls(), 1);
  EXPECT_EQ(server->counters().requests, 1u);
}

TEST_F(HealthServerTest, AProviderHealthMemberIsLeftAsItIs) {
  auto doc = RecordingProvider::exampleDocument();
  doc["health"] = {{"requests", 42}};
  provider_.setDocument(doc);
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("status"));
  auto reply = c.readJson();
  ASSERT_TRUE(reply.has_value());
  EXPECT_EQ(*reply, doc);
}

TEST_F(HealthServerTest, SeveralRequestsPerConnectionAnsweredInOrder) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  // Pipelined in one write, CRLF and blanks tolerated.
  ASSERT_TRUE(c.sendAll("status\r\n  help \nstatus\nrecord pause\n"));
  auto a = c.readJson();
  auto b = c.readJson();
  auto d = c.readJson();
  auto e = c.readJson();
  ASSERT_TRUE(a && b && d && e);
  EXPECT_EQ((*a)["state"], "running");
  EXPECT_EQ((*b)["ok"], true);
  EXPECT_TRUE((*b)["requests"].is_array());
  EXPECT_EQ((*d)["state"], "running");
  EXPECT_EQ((*e)["ok"], true);
  EXPECT_EQ(provider_.statusCalls(), 2);
}

TEST_F(HealthServerTest, ALastRequestWithoutNewlineIsAnsweredWhenTheClientShutsDown) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.sendAll("status"));
  ASSERT_EQ(shutdown(c.fd(), SHUT_WR), 0);
  auto doc = c.readJson();
  ASSERT_TRUE(doc.has_value());
  EXPECT_EQ((*doc)["state"], "running");
  EXPECT_TRUE(c.closedByPeer());
}

TEST_F(HealthServerTest, ControlWordsReachTheProvider) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("set altitude 80"));
  auto r1 = c.readJson();
  ASSERT_TRUE(r1.has_value());
  EXPECT_EQ((*r1)["ok"], true);  // the provider's data cannot override "ok"
  EXPECT_EQ((*r1)["message"], "altitude set");
  EXPECT_EQ((*r1)["altitude_m"], 80.0);
  for (const char* req : {"set disparity 14.2", "record pause", "record resume", "session new"}) {
    ASSERT_TRUE(c.request(req));
    auto r = c.readJson();
    ASSERT_TRUE(r.has_value()) << req;
    EXPECT_EQ((*r)["ok"], true) << req;
  }
  const std::vector<std::vector<std::string>> expected = {{"set", "altitude", "80"},
                                                          {"set", "disparity", "14.2"},
                                                          {"record", "pause"},
                                                          {"record", "resume"},
                                                          {"session", "new"}};
  EXPECT_EQ(provider_.controls(), expected);
}

TEST_F(HealthServerTest, TheProvidersRefusalIsAnErrorReply) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("set altitude 5"));
  auto r = c.readJson();
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(*r, (nlohmann::json{{"ok", false}, {"error", "altitude 5 m is below 10 m"}}));
  EXPECT_EQ(server->counters().errors, 1u);
}

TEST_F(HealthServerTest, MalformedControlRequestsNeverReachTheProvider) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"set altitude abc", "set altitude: 'abc' is not a number"},
      {"set altitude 1e999", "set altitude: '1e999' is not a number"},
      {"set altitude nan", "set altitude: 'nan' is not a number"},
      {"set altitude", "usage: set disparity <px> | set altitude <m>"},
      {"set speed 3", "usage: set disparity <px> | set altitude <m>"},
      {"record", "usage: record pause | record resume"},
      {"record stop now", "usage: record pause | record resume"},
      {"session old", "usage: session new"},
      {"status please", "unknown request 'status please'"},
      {"reboot", "unknown request 'reboot'"},
      {"", "empty request"},
  };
  for (const auto& [req, error] : cases) {
    ASSERT_TRUE(c.request(req));
    auto r = c.readJson();
    ASSERT_TRUE(r.has_value()) << req;
    EXPECT_EQ((*r)["ok"], false) << req;
    EXPECT_EQ((*r)["error"], error) << req;
  }
  EXPECT_TRUE(provider_.controls().empty());
  EXPECT_EQ(server->counters().errors, cases.size());
}

TEST_F(HealthServerTest, NonPrintableBytesAreNotEchoedRaw) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.sendAll(std::string("frob\x01\xff\x1b[2J\0x", 12) + "\n"));
  auto line = c.readLine();
  ASSERT_TRUE(line.has_value());
  for (unsigned char ch : *line) EXPECT_TRUE(ch >= 0x20 && ch < 0x7f) << int(ch);
  auto r = nlohmann::json::parse(*line);
  EXPECT_EQ(r["error"], "unknown request 'frob\\x01\\xff\\x1b[2J\\x00x'");
}

TEST_F(HealthServerTest, SocketIsMode0660AndTheParentIsCreated0750) {
  options_.socketPath = dir_.path() / "run" / "alignd" / "alignd.sock";
  auto server = startServer();
  ASSERT_TRUE(server);
  struct stat st {};
  ASSERT_EQ(lstat(options_.socketPath.c_str(), &st), 0);
  EXPECT_TRUE(S_ISSOCK(st.st_mode));
  EXPECT_EQ(st.st_mode & 07777, 0660u);
  ASSERT_EQ(stat((dir_.path() / "run" / "alignd").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0750u);
  // No temporary name is left behind.
  int entries = 0;
  for ([[maybe_unused]] auto& e :
       std::filesystem::directory_iterator(options_.socketPath.parent_path())) {
    ++entries;
  }
  EXPECT_EQ(entries, 1);
}

TEST_F(HealthServerTest, StopRemovesTheSocketAndClosesClients) {
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("status"));
  ASSERT_TRUE(c.readJson().has_value());
  server->stop();
  EXPECT_TRUE(c.closedByPeer());
  EXPECT_FALSE(std::filesystem::exists(options_.socketPath));
  LineClient late;
  EXPECT_EQ(late.connect(options_.socketPath), ENOENT);
  server->stop();  // idempotent
}

TEST_F(HealthServerTest, AStaleSocketIsReplaced) {
  {
    // A socket file left by a daemon that died: bound, then closed.
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, options_.socketPath.c_str(), sizeof(addr.sun_path) - 1);
    ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    close(fd);
  }
  ASSERT_TRUE(std::filesystem::is_socket(options_.socketPath));
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient c = connected();
  ASSERT_TRUE(c.request("status"));
  EXPECT_TRUE(c.readJson().has_value());
}

TEST_F(HealthServerTest, ALiveSocketOrAnotherFileIsNotTakenOver) {
  auto first = startServer();
  ASSERT_TRUE(first);
  HealthServer second(options_, provider_);
  Status s = second.start();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find(options_.socketPath.string()), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("already running"), std::string::npos) << s.message();
  second.stop();
  // The first one still serves, and its socket is still there.
  LineClient c = connected();
  ASSERT_TRUE(c.request("status"));
  EXPECT_TRUE(c.readJson().has_value());

  const auto regular = dir_.path() / "notasocket";
  std::ofstream(regular) << "precious";
  HealthServerOptions o = options_;
  o.socketPath = regular;
  HealthServer third(o, provider_);
  s = third.start();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("is not a socket"), std::string::npos) << s.message();
  EXPECT_TRUE(std::filesystem::is_regular_file(regular));
}

TEST_F(HealthServerTest, AnOverlongPathIsAnErrorNamingIt) {
  options_.socketPath = dir_.path() / std::string(120, 'x');
  HealthServer server(options_, provider_);
  const Status s = server.start();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find(options_.socketPath.string()), std::string::npos) << s.message();
}

// --- abuse -----------------------------------------------------------------

// A well-behaved client asking for status in a loop on its own thread; every
// request must be answered within the generous bound while others misbehave.
class WellBehavedClient {
 public:
  explicit WellBehavedClient(const std::filesystem::path& path) {
    connectErr_ = client_.connect(path);
    thread_ = std::thread([this] {
      while (!stop_.load()) {
        if (!client_.request("status")) {
          failures_++;
          return;
        }
        auto r = client_.readJson();
        if (!r || !r->contains("state")) {
          failures_++;
          return;
        }
        answered_++;
      }
    });
  }
  // Stops after at least `atLeast` further answers (so the abuse overlapped).
  void finish(int atLeast = 20) {
    const int target = answered_.load() + atLeast;
    while (answered_.load() < target && failures_.load() == 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    stop_ = true;
    thread_.join();
  }
  int connectErr() const { return connectErr_; }
  int answered() const { return answered_.load(); }
  int failures() const { return failures_.load(); }

 private:
  LineClient client_;
  int connectErr_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<int> answered_{0};
  std::atomic<int> failures_{0};
  std::thread thread_;
};

TEST_F(HealthServerTest, SixtyFourClientsAtOnceFirstThirtyTwoServedRestRejected) {
  auto server = startServer();
  ASSERT_TRUE(server);
  std::vector<LineClient> clients(64);
  for (auto& c : clients) ASSERT_EQ(c.connect(options_.socketPath), 0);
  ASSERT_TRUE(eventually(
      *server, [](const HealthCounters& k) { return k.clientsNow + k.clientsRejected == 64; }));
  for (auto& c : clients) c.request("status");  // a rejected one may see EPIPE: fine
  int served = 0;
  int rejected = 0;
  for (std::size_t i = 0; i < clients.size(); ++i) {
    auto r = clients[i].readJson();
    ASSERT_TRUE(r.has_value()) << "client " << i << " got no line";
    if (r->contains("state")) {
      EXPECT_LT(i, 32u) << "served out of order";
      ++served;
    } else {
      EXPECT_GE(i, 32u);
      EXPECT_EQ(*r, (nlohmann::json{{"ok", false}, {"error", "too many clients (32)"}}));
      EXPECT_TRUE(clients[i].closedByPeer());
      ++rejected;
    }
  }
  EXPECT_EQ(served, 32);
  EXPECT_EQ(rejected, 32);
  EXPECT_EQ(server->counters().clientsRejected, 32u);
  // Served clients keep their connection for more requests.
  ASSERT_TRUE(clients[0].request("status"));
  EXPECT_TRUE(clients[0].readJson().has_value());
  // Slots free up when clients leave.
  for (auto& c : clients) c.close();
  ASSERT_TRUE(eventually(*server, [](const HealthCounters& k) { return k.clientsNow == 0; }));
  LineClient again = connected();
  ASSERT_TRUE(again.request("status"));
  auto r = again.readJson();
  ASSERT_TRUE(r.has_value());
  EXPECT_TRUE(r->contains("state"));
}

TEST_F(HealthServerTest, AMebibyteLineWithoutNewlineIsRefusedAndClosedOthersServed) {
  auto server = startServer();
  ASSERT_TRUE(server);
  WellBehavedClient good(options_.socketPath);
  ASSERT_EQ(good.connectErr(), 0);
  LineClient bad = connected();
  const std::string mebibyte(1 << 20, 'a');
  EXPECT_FALSE(bad.sendAll(mebibyte)) << "the server read a whole MiB without closing";
  EXPECT_EQ(bad.lastErrno(), EPIPE);
  auto r = bad.readJson();
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(*r, (nlohmann::json{{"ok", false}, {"error", "request too long (limit 4096 bytes)"}}));
  EXPECT_TRUE(bad.closedByPeer());
  // A line just at the limit is still a request (an unknown one).
  LineClient edge = connected();
  ASSERT_TRUE(edge.request(std::string(4096, 'b')));
  auto e = edge.readJson();
  ASSERT_TRUE(e.has_value());
  EXPECT_EQ((*e)["error"].get<std::string>().rfind("unknown request 'bbbb", 0), 0u);
  good.finish();
  EXPECT_EQ(good.failures(), 0);
}

TEST_F(HealthServerTest, AClientThatNeverReadsIsDroppedOthersUnaffected) {
  auto server = startServer();
  ASSERT_TRUE(server);
  WellBehavedClient good(options_.socketPath);
  ASSERT_EQ(good.connectErr(), 0);
  LineClient deaf = connected();
  // Requests until the server hangs up on it (each status reply is ~600 bytes;
  // the socket buffer plus 64 KiB of queue hold a few hundred).
  int sent = 0;
  while (sent < 100'000 && deaf.request("status")) ++sent;
  EXPECT_LT(sent, 100'000) << "never dropped";
  EXPECT_TRUE(eventually(*server, [](const HealthCounters& k) { return k.clientsDropped == 1; }));
  good.finish();
  EXPECT_EQ(good.failures(), 0);
  EXPECT_GE(good.answered(), 20);
}

TEST_F(HealthServerTest, BinaryGarbageGetsErrorRepliesNotACrash) {
  auto server = startServer();
  ASSERT_TRUE(server);
  std::mt19937 rng(1234);
  std::uniform_int_distribution<int> byte(0, 255);
  std::uniform_int_distribution<int> length(1, 300);
  LineClient c = connected();
  for (int line = 0; line < 200; ++line) {
    std::string junk;
    const int n = length(rng);
    for (int i = 0; i < n; ++i) {
      char ch = static_cast<char>(byte(rng));
      junk.push_back(ch == '\n' ? '\0' : ch);
    }
    ASSERT_TRUE(c.request(junk));
    auto r = c.readJson();
    ASSERT_TRUE(r.has_value()) << "line " << line;
    EXPECT_EQ((*r)["ok"], false);
  }
  ASSERT_TRUE(c.request("status"));
  auto r = c.readJson();
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ((*r)["state"], "running");
}

TEST_F(HealthServerTest, IdleClientsAreClosed) {
  options_.idleTimeout = std::chrono::milliseconds(200);
  auto server = startServer();
  ASSERT_TRUE(server);
  LineClient idle = connected();
  EXPECT_TRUE(idle.closedByPeer());
  EXPECT_EQ(server->counters().clientsTimedOut, 1u);
}

TEST_F(HealthServerTest, AllAbuseAtOnceWhileAWellBehavedClientIsServed) {
  auto server = startServer();
  ASSERT_TRUE(server);
  WellBehavedClient good(options_.socketPath);
  ASSERT_EQ(good.connectErr(), 0);
  std::atomic<bool> stop{false};
  // Each abuser marks its kind of abuse as under way once it has done it.
  std::atomic<int> underWay{0};
  std::vector<std::thread> abusers;
  abusers.emplace_back([&] {  // overlong lines
    bool counted = false;
    while (!stop) {
      LineClient c;
      if (c.connect(options_.socketPath) != 0) continue;
      c.sendAll(std::string(64 * 1024, 'x'));
      if (!std::exchange(counted, true)) underWay++;
    }
  });
  abusers.emplace_back([&] {  // never reads
    bool counted = false;
    while (!stop) {
      LineClient c;
      if (c.connect(options_.socketPath) != 0) continue;
      for (int i = 0; i < 5000 && !stop && c.request("status"); ++i) {
        if (!std::exchange(counted, true)) underWay++;
      }
    }
  });
  abusers.emplace_back([&] {  // connection churn beyond the limit
    bool counted = false;
    while (!stop) {
      std::vector<LineClient> burst(40);
      for (auto& c : burst) c.connect(options_.socketPath);
      if (!std::exchange(counted, true)) underWay++;
    }
  });
  abusers.emplace_back([&] {  // garbage, half-lines, abrupt closes
    std::mt19937 rng(99);
    bool counted = false;
    while (!stop) {
      LineClient c;
      if (c.connect(options_.socketPath) != 0) continue;
      std::string junk(static_cast<std::size_t>(rng() % 2000), '\0');
      for (auto& ch : junk) ch = static_cast<char>(rng());
      c.sendAll(junk);
      if (!std::exchange(counted, true)) underWay++;
    }
  });
  // Every kind of abuse is going on while the good client's next 50 requests
  // are answered (and it goes on until they are).
  const auto abuseDeadline =
      std::chrono::steady_clock::now() + std::chrono::milliseconds(test::kWaitMs);
  while (underWay.load() < 4 && std::chrono::steady_clock::now() < abuseDeadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_EQ(underWay.load(), 4) << "not every abuser got going";
  good.finish(50);
  stop = true;
  for (auto& t : abusers) t.join();
  EXPECT_EQ(good.failures(), 0);
  // Still fully working afterwards, once the abusers' closed connections have
  // been reaped (a new client may be told "too many clients" until then).
  std::optional<nlohmann::json> r;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(test::kWaitMs);
  do {
    // The listen backlog may still be full of the abusers' connections
    // (connect: EAGAIN): that, too, is retried until the deadline.
    LineClient c;
    if (c.connect(options_.socketPath) != 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    ASSERT_TRUE(c.request("status"));
    r = c.readJson();
    ASSERT_TRUE(r.has_value());
    if (r->contains("state")) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  } while (std::chrono::steady_clock::now() < deadline);
  ASSERT_TRUE(r.has_value()) << "no status answer before the deadline";
  EXPECT_EQ((*r)["state"], "running") << r->dump();
}

}  // namespace
}  // namespace alignd
