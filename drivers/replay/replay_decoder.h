#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"
#include "drivers/replay/replay_decode_abi.h"

namespace alignd {

// The replay decode module (replay_decode_abi.h), loaded with dlopen() on first
// use and kept for the life of the process (never unloaded: FFmpeg and its
// plugins do not expect it).
//
// Where it is looked for, in order:
//   1. $ALIGND_REPLAY_DECODER, when set and not empty (nothing else is tried);
//   2. a program running from the build tree: the module built beside it;
//   3. otherwise the install location relative to the program:
//      <bindir>/../<libdir>/alignd/alignd-replay-decode.so (for /usr/bin/alignd:
//      /usr/lib/<multiarch>/alignd/alignd-replay-decode.so).
//
// Thread safety: thread-safe (load() serialises). A failed load is not
// remembered: the next load() tries again.
class ReplayDecodeModule {
 public:
  // The module, loaded if needed. The error names the path, the reason from
  // dlerror() or the ABI version that does not match.
  static Result<const ReplayDecodeModule*> load();
  // The path load() uses now.
  static std::string path();

  struct VideoCloser {
    const ReplayDecodeModule* module = nullptr;
    void operator()(alignd_video* v) const { module->videoClose_(v); }
  };
  struct DecoderDestroyer {
    const ReplayDecodeModule* module = nullptr;
    void operator()(alignd_image_decoder* d) const { module->decoderDestroy_(d); }
  };
  using Video = std::unique_ptr<alignd_video, VideoCloser>;
  using ImageDecoder = std::unique_ptr<alignd_image_decoder, DecoderDestroyer>;

  // Opens a video (OpenCV's FFmpeg backend); the error says why not.
  Result<Video> openVideo(const std::string& file) const;
  void videoInfo(const Video& video, double* fps, std::int64_t* frameCount) const;
  // The next frame as a header onto the module's memory (valid until the next
  // read or the close); false at the end or on an undecodable frame.
  bool readVideo(const Video& video, cv::Mat& frame) const;

  // Null when out of memory.
  ImageDecoder makeImageDecoder() const;
  // Decodes `file` as stored into a header onto the decoder's memory (valid
  // until its next decode); false when missing, not an image or corrupt.
  bool decodeImage(const ImageDecoder& decoder, const char* file, cv::Mat& image) const;

 private:
  ReplayDecodeModule() = default;

  void* handle_ = nullptr;
  decltype(&alignd_video_open) videoOpen_ = nullptr;
  decltype(&alignd_video_info) videoInfo_ = nullptr;
  decltype(&alignd_video_read) videoRead_ = nullptr;
  decltype(&alignd_video_close) videoClose_ = nullptr;
  decltype(&alignd_image_decoder_create) decoderCreate_ = nullptr;
  decltype(&alignd_image_decode) decode_ = nullptr;
  decltype(&alignd_image_decoder_destroy) decoderDestroy_ = nullptr;
};

}  // namespace alignd
