// alignctl: the health and control client of alignd. Talks the line protocol
// of daemon/health/README.md over the daemon's Unix socket.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "tools/alignctl/control_client.h"
#include "tools/alignctl/status_view.h"

namespace {

using alignd::ctl::Exchange;
using alignd::ctl::ExitCode;

volatile std::sig_atomic_t gInterrupted = 0;

void onSignal(int) {
  gInterrupted = 1;
}

int code(ExitCode c) {
  return static_cast<int>(c);
}

struct Options {
  std::string socket = "/run/alignd/alignd.sock";
  double timeoutS = 3.0;
  bool json = false;
};

std::chrono::milliseconds timeoutOf(const Options& o) {
  return std::chrono::milliseconds(static_cast<long long>(o.timeoutS * 1000.0));
}

// Parses a reply line; on failure prints why and returns kProtocol.
ExitCode parseReply(const Options& o, const Exchange& ex, nlohmann::json& doc) {
  doc = nlohmann::json::parse(ex.reply, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) {
    std::cerr << "alignctl: alignd socket " << o.socket << ": reply is not JSON: " << ex.reply
              << "\n";
    return ExitCode::kProtocol;
  }
  return ExitCode::kOk;
}

bool isErrorReply(const nlohmann::json& doc) {
  auto it = doc.is_object() ? doc.find("ok") : doc.end();
  return doc.is_object() && it != doc.end() && it->is_boolean() && !it->get<bool>();
}

std::string errorOf(const nlohmann::json& doc) {
  auto it = doc.find("error");
  return it != doc.end() && it->is_string() ? it->get<std::string>() : doc.dump();
}

// One status fetch: the text to show, and the exit code.
ExitCode fetchStatus(const Options& o, std::string& shown) {
  const Exchange ex = alignd::ctl::requestOnce(o.socket, "status", timeoutOf(o));
  if (ex.code != ExitCode::kOk) {
    shown = "alignctl: " + ex.error + "\n";
    return ex.code;
  }
  nlohmann::json doc;
  if (ExitCode c = parseReply(o, ex, doc); c != ExitCode::kOk) return c;
  if (isErrorReply(doc)) {
    shown = "alignctl: alignd: " + errorOf(doc) + "\n";
    return ExitCode::kDaemonError;
  }
  shown = o.json ? ex.reply + "\n" : alignd::ctl::formatStatus(doc);
  return ExitCode::kOk;
}

int runStatus(const Options& o) {
  std::string shown;
  const ExitCode c = fetchStatus(o, shown);
  (c == ExitCode::kOk ? std::cout : std::cerr) << shown;
  return code(c);
}

int runWatch(const Options& o, double intervalS) {
  struct sigaction sa {};
  sa.sa_handler = onSignal;  // no SA_RESTART: let the sleep end at once
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  const auto interval = std::chrono::milliseconds(static_cast<long long>(intervalS * 1000.0));
  while (!gInterrupted) {
    std::string shown;
    fetchStatus(o, shown);  // a daemon that restarts shows as unreachable, then comes back
    const std::time_t now = std::time(nullptr);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%F %T", std::localtime(&now));
    std::cout << "\033[H\033[2J"
              << "alignctl watch  " << o.socket << "  " << stamp << "\n\n"
              << shown << std::flush;
    const auto until = std::chrono::steady_clock::now() + interval;
    while (!gInterrupted && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  std::cout << "\n";
  return 0;
}

int runControl(const Options& o, const std::string& request) {
  const Exchange ex = alignd::ctl::requestOnce(o.socket, request, timeoutOf(o));
  if (ex.code != ExitCode::kOk) {
    std::cerr << "alignctl: " << ex.error << "\n";
    return code(ex.code);
  }
  nlohmann::json doc;
  if (ExitCode c = parseReply(o, ex, doc); c != ExitCode::kOk) return code(c);
  if (isErrorReply(doc)) {
    if (o.json) {
      std::cout << ex.reply << "\n";
    } else {
      std::cerr << "alignctl: alignd refused '" << request << "': " << errorOf(doc) << "\n";
    }
    return code(ExitCode::kDaemonError);
  }
  if (o.json) {
    std::cout << ex.reply << "\n";
  } else {
    auto it = doc.is_object() ? doc.find("message") : doc.end();
    std::cout << (it != doc.end() && it->is_string() ? it->get<std::string>() : "ok");
    if (doc.is_object()) {
      for (const auto& [key, value] : doc.items()) {
        if (key != "ok" && key != "message") std::cout << "  " << key << "=" << value.dump();
      }
    }
    std::cout << "\n";
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"alignctl: health and control client of alignd"};
  app.fallthrough();  // global options may follow the subcommand
  app.require_subcommand(1);
  Options o;
  app.add_option("--socket", o.socket, "the daemon's socket")
      ->envname("ALIGND_SOCKET")
      ->capture_default_str();
  app.add_option("--timeout", o.timeoutS, "seconds to wait for the daemon")
      ->check(CLI::Range(0.05, 600.0))
      ->capture_default_str();
  app.add_flag("--json", o.json, "print the daemon's JSON reply as it is");

  auto* status = app.add_subcommand("status", "show the daemon's state");
  double intervalS = 1.0;
  auto* watch = app.add_subcommand("watch", "show the state, refreshed until Ctrl-C");
  watch->add_option("--interval", intervalS, "seconds between refreshes")
      ->check(CLI::Range(0.1, 3600.0))
      ->capture_default_str();

  std::string value;
  auto* set = app.add_subcommand("set", "change a setting of the running daemon");
  set->require_subcommand(1);
  auto* setDisparity = set->add_subcommand("disparity", "use a fixed disparity (pixels)");
  setDisparity->add_option("px", value, "disparity in pixels")->required()->check(CLI::Number);
  auto* setAltitude = set->add_subcommand("altitude", "derive the disparity from an altitude");
  setAltitude->add_option("m", value, "distance to ground in metres")
      ->required()
      ->check(CLI::Validator(
          [](std::string& text) -> std::string {
            char* end = nullptr;
            const double v = std::strtod(text.c_str(), &end);
            const bool ok = !text.empty() && *end == '\0' && std::isfinite(v) && v > 0.0;
            return ok ? std::string() : "'" + text + "' is not a number > 0";
          },
          "M>0"));

  auto* record = app.add_subcommand("record", "pause or resume writing to storage");
  record->require_subcommand(1);
  auto* pause = record->add_subcommand("pause", "stop writing frame sets (the pipeline runs on)");
  auto* resume = record->add_subcommand("resume", "write frame sets again");

  auto* session = app.add_subcommand("session", "recording sessions");
  session->require_subcommand(1);
  auto* sessionNew = session->add_subcommand("new", "close the session, start a new directory");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : code(ExitCode::kUsage);
  }

  if (*status) return runStatus(o);
  if (*watch) return runWatch(o, intervalS);
  if (*setDisparity) return runControl(o, "set disparity " + value);
  if (*setAltitude) return runControl(o, "set altitude " + value);
  if (*pause) return runControl(o, "record pause");
  if (*resume) return runControl(o, "record resume");
  if (*sessionNew) return runControl(o, "session new");
  std::cerr << app.help();
  return code(ExitCode::kUsage);
}
