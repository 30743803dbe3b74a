// The replay decode module (alignd-replay-decode.so): the C interface of
// replay_decode_abi.h over OpenCV's imgcodecs and videoio. Only the functions
// of that header are exported.

#include "drivers/replay/replay_decode_abi.h"

#include <cstdio>
#include <exception>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#define ALIGND_REPLAY_DECODE_EXPORT __attribute__((visibility("default")))

struct alignd_video {
  cv::VideoCapture capture;
  cv::Mat frame;  // reused: OpenCV decodes into it in place when the size stays
};

struct alignd_image_decoder {
  cv::Mat image;
};

namespace {

void putError(char* err, std::size_t errSize, const char* message) {
  if (err != nullptr && errSize > 0) std::snprintf(err, errSize, "%s", message);
}

void describe(const cv::Mat& m, alignd_decoded_image* out) {
  out->width = m.cols;
  out->height = m.rows;
  out->cv_type = m.type();
  out->stride = m.step[0];
  out->data = m.data;
}

}  // namespace

extern "C" {

ALIGND_REPLAY_DECODE_EXPORT uint32_t alignd_replay_decode_abi_version(void) {
  return ALIGND_REPLAY_DECODE_ABI_VERSION;
}

ALIGND_REPLAY_DECODE_EXPORT alignd_video* alignd_video_open(const char* path, char* err,
                                                            size_t err_size) {
  try {
    auto* v = new alignd_video;
    if (v->capture.open(path, cv::CAP_FFMPEG)) return v;
    delete v;
    putError(err, err_size,
             "OpenCV's FFmpeg backend cannot open it (not a video, unsupported codec, or a "
             "truncated MP4 without its index)");
  } catch (const std::exception& e) {
    putError(err, err_size, (std::string("OpenCV's FFmpeg backend failed: ") + e.what()).c_str());
  } catch (...) {
    putError(err, err_size, "OpenCV's FFmpeg backend failed");
  }
  return nullptr;
}

ALIGND_REPLAY_DECODE_EXPORT void alignd_video_info(const alignd_video* video, double* fps,
                                                   int64_t* frame_count) {
  double rate = 0.0;
  double count = -1.0;
  try {
    rate = video->capture.get(cv::CAP_PROP_FPS);
    count = video->capture.get(cv::CAP_PROP_FRAME_COUNT);
  } catch (...) {
    // Unknown then.
  }
  if (fps != nullptr) *fps = rate > 0.0 && rate < 1e9 ? rate : 0.0;
  if (frame_count != nullptr) {
    *frame_count = count >= 1.0 && count < 9e18 ? static_cast<int64_t>(count + 0.5) : -1;
  }
}

ALIGND_REPLAY_DECODE_EXPORT int alignd_video_read(alignd_video* video, alignd_decoded_image* out) {
  try {
    if (!video->capture.read(video->frame) || video->frame.empty()) return 0;
    describe(video->frame, out);
    return 1;
  } catch (...) {
    return 0;
  }
}

ALIGND_REPLAY_DECODE_EXPORT void alignd_video_close(alignd_video* video) {
  try {
    delete video;
  } catch (...) {
    // Nothing more to release.
  }
}

ALIGND_REPLAY_DECODE_EXPORT alignd_image_decoder* alignd_image_decoder_create(void) {
  try {
    return new alignd_image_decoder;
  } catch (...) {
    return nullptr;
  }
}

ALIGND_REPLAY_DECODE_EXPORT int alignd_image_decode(alignd_image_decoder* decoder, const char* path,
                                                    alignd_decoded_image* out) {
  try {
    decoder->image = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (decoder->image.empty()) return 0;
    describe(decoder->image, out);
    return 1;
  } catch (...) {
    decoder->image.release();
    return 0;
  }
}

ALIGND_REPLAY_DECODE_EXPORT void alignd_image_decoder_destroy(alignd_image_decoder* decoder) {
  delete decoder;
}

}  // extern "C"
