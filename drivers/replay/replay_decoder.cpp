#include "drivers/replay/replay_decoder.h"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <system_error>

namespace alignd {

namespace fs = std::filesystem;

namespace {

// Set by drivers/replay/CMakeLists.txt.
constexpr const char* kBuildTree = ALIGND_REPLAY_BUILD_TREE;
constexpr const char* kBuiltModule = ALIGND_REPLAY_DECODER_BUILD_PATH;
constexpr const char* kInstalledRelativeToBindir = ALIGND_REPLAY_DECODER_INSTALL_REL;
constexpr const char* kEnv = "ALIGND_REPLAY_DECODER";

bool isUnder(const fs::path& file, const fs::path& dir) {
  const auto [d, f] = std::mismatch(dir.begin(), dir.end(), file.begin(), file.end());
  return d == dir.end();
}

std::mutex& loadMutex() {
  static std::mutex m;
  return m;
}

}  // namespace

std::string ReplayDecodeModule::path() {
  if (const char* env = std::getenv(kEnv); env != nullptr && *env != '\0') return env;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return kBuiltModule;  // no /proc: the best guess there is
  const fs::path tree = fs::weakly_canonical(kBuildTree, ec);
  if (!ec && isUnder(exe, tree)) return kBuiltModule;
  return (exe.parent_path() / kInstalledRelativeToBindir).lexically_normal().string();
}

Result<const ReplayDecodeModule*> ReplayDecodeModule::load() {
  std::lock_guard lock(loadMutex());
  static const ReplayDecodeModule* loaded = nullptr;
  if (loaded != nullptr) return loaded;

  const std::string file = path();
  const std::string what = "the replay decoder module '" + file + "'" +
                           (std::getenv(kEnv) != nullptr && *std::getenv(kEnv) != '\0'
                                ? std::string(" (from $") + kEnv + ")"
                                : std::string());
  dlerror();
  void* handle = ::dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) {
    const char* why = dlerror();
    return Status::error("cannot load " + what + ": " + (why != nullptr ? why : "dlopen failed") +
                         " (needed for video files and images other than binary PGM; set " + kEnv +
                         " to its path)");
  }
  std::string missing;
  auto symbol = [&](const char* name) {
    void* p = ::dlsym(handle, name);
    if (p == nullptr) missing += std::string(missing.empty() ? "" : ", ") + name;
    return p;
  };
  auto* version = reinterpret_cast<decltype(&alignd_replay_decode_abi_version)>(
      symbol("alignd_replay_decode_abi_version"));
  auto module = std::unique_ptr<ReplayDecodeModule>(new ReplayDecodeModule);
  module->videoOpen_ = reinterpret_cast<decltype(videoOpen_)>(symbol("alignd_video_open"));
  module->videoInfo_ = reinterpret_cast<decltype(videoInfo_)>(symbol("alignd_video_info"));
  module->videoRead_ = reinterpret_cast<decltype(videoRead_)>(symbol("alignd_video_read"));
  module->videoClose_ = reinterpret_cast<decltype(videoClose_)>(symbol("alignd_video_close"));
  module->decoderCreate_ =
      reinterpret_cast<decltype(decoderCreate_)>(symbol("alignd_image_decoder_create"));
  module->decode_ = reinterpret_cast<decltype(decode_)>(symbol("alignd_image_decode"));
  module->decoderDestroy_ =
      reinterpret_cast<decltype(decoderDestroy_)>(symbol("alignd_image_decoder_destroy"));
  if (!missing.empty()) {
    ::dlclose(handle);
    return Status::error("cannot use " + what + ": it lacks " + missing);
  }
  if (const std::uint32_t v = version(); v != ALIGND_REPLAY_DECODE_ABI_VERSION) {
    ::dlclose(handle);
    return Status::error("cannot use " + what + ": its interface version is " + std::to_string(v) +
                         ", this alignd needs " + std::to_string(ALIGND_REPLAY_DECODE_ABI_VERSION) +
                         " (a module of another alignd build)");
  }
  module->handle_ = handle;
  loaded = module.release();  // kept for the life of the process
  return loaded;
}

Result<ReplayDecodeModule::Video> ReplayDecodeModule::openVideo(const std::string& file) const {
  char err[512] = {};
  alignd_video* v = videoOpen_(file.c_str(), err, sizeof err);
  if (v == nullptr) return Status::error(err[0] != '\0' ? err : "cannot open it");
  return Video(v, VideoCloser{this});
}

void ReplayDecodeModule::videoInfo(const Video& video, double* fps,
                                   std::int64_t* frameCount) const {
  std::int64_t count = -1;
  videoInfo_(video.get(), fps, &count);
  *frameCount = count;
}

namespace {

cv::Mat headerOnto(const alignd_decoded_image& d) {
  // A header onto the module's memory: no allocation, no copy.
  return cv::Mat(d.height, d.width, d.cv_type, const_cast<void*>(d.data), d.stride);
}

}  // namespace

bool ReplayDecodeModule::readVideo(const Video& video, cv::Mat& frame) const {
  alignd_decoded_image d{};
  if (videoRead_(video.get(), &d) != 1 || d.data == nullptr) return false;
  frame = headerOnto(d);
  return true;
}

ReplayDecodeModule::ImageDecoder ReplayDecodeModule::makeImageDecoder() const {
  return ImageDecoder(decoderCreate_(), DecoderDestroyer{this});
}

bool ReplayDecodeModule::decodeImage(const ImageDecoder& decoder, const char* file,
                                     cv::Mat& image) const {
  alignd_decoded_image d{};
  if (decode_(decoder.get(), file, &d) != 1 || d.data == nullptr) return false;
  image = headerOnto(d);
  return true;
}

}  // namespace alignd
