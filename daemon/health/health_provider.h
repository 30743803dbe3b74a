#pragma once

#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace alignd {

// The answer to one control request. On success the reply line is
//   {"ok":true,"message":"...", <the members of data, if data is an object>}
// and on failure
//   {"ok":false,"error":"..."}.
struct ControlReply {
  bool ok = false;
  std::string message;            // what was done (ok) or why not (error)
  nlohmann::json data = nullptr;  // optional extra members of the reply (an object)

  static ControlReply success(std::string message, nlohmann::json data = nullptr) {
    return ControlReply{true, std::move(message), std::move(data)};
  }
  static ControlReply failure(std::string error) {
    return ControlReply{false, std::move(error), nullptr};
  }
};

// What the health server asks of the rest of the daemon. The pipeline
// implements it: status() reads the stages' counters (atomics) and builds the
// status document (schema in daemon/health/README.md); control() posts the
// command to the stage that owns the setting and returns at once, so that
// neither call ever waits on the frame path.
//
// Thread safety: the HealthServer calls both methods only from its own thread,
// one call at a time; an implementation need not be reentrant. The server
// borrows the provider: it must outlive the server's stop().
//
// control() receives the request split on blanks, already checked against the
// grammar (see HealthServer): one of
//   {"set","disparity","<px>"}  {"set","altitude","<m>"}
//   {"record","pause"}  {"record","resume"}  {"session","new"}
// where the numbers parse as finite doubles. Range checks (altitude > 0, ...)
// are the provider's. Both methods may throw; the server turns an exception
// into an error reply.
class HealthProvider {
 public:
  virtual ~HealthProvider() = default;
  virtual nlohmann::json status() = 0;
  virtual ControlReply control(const std::vector<std::string>& words) = 0;
};

}  // namespace alignd
