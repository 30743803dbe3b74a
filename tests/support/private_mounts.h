#pragma once
// Mounting a tmpfs in a test without being root: the process enters a mount
// namespace of its own and, where mounting needs a privilege it lacks, a user
// namespace too with this user as its root (what `unshare -rm` does). Its
// mounts are then its own and its children's, and go with it.
#include <sched.h>
#include <sys/mount.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>

namespace alignd::test {

// Call while the process has one thread (from a static initializer); once per
// process. "" or the reason it could not.
inline std::string enterPrivateMounts() {
  static const std::string why = []() -> std::string {
    auto write = [](const char* path, const std::string& text) {
      std::ofstream out(path);
      out << text;
      out.close();
      return out.good();
    };
    if (::unshare(CLONE_NEWNS) != 0) {
      const uid_t uid = ::getuid();
      const gid_t gid = ::getgid();
      if (::unshare(CLONE_NEWUSER | CLONE_NEWNS) != 0) {
        return std::string("cannot create a user and mount namespace: ") + std::strerror(errno);
      }
      write("/proc/self/setgroups", "deny");
      if (!write("/proc/self/uid_map", "0 " + std::to_string(uid) + " 1") ||
          !write("/proc/self/gid_map", "0 " + std::to_string(gid) + " 1")) {
        return "cannot map the user into the new user namespace";
      }
    }
    // Nothing mounted here propagates to the namespace the process came from.
    if (::mount("none", "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0) {
      return std::string("cannot make the mounts private: ") + std::strerror(errno);
    }
    return {};
  }();
  return why;
}

}  // namespace alignd::test
