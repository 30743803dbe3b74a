// libFuzzer target: the control-socket request parser (one request line ->
// words, or why it is refused). It must never crash, split into words that
// hold a space or a tab, or put anything but printable ASCII into an error message
// (the message goes back over the socket as JSON and into the log).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "daemon/health/health_server.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  const alignd::RequestLine r = alignd::parseRequestLine(line);
  for (const auto& w : r.words) {
    if (w.empty() || w.find_first_of(" \t") != std::string::npos) std::abort();
  }
  if (r.error.empty()) {
    if (r.words.empty()) std::abort();
  }
  for (const char ch : r.error) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c >= 0x7f) std::abort();  // printable ASCII only
  }
  return 0;
}
