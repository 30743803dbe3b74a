#pragma once

// The C interface of the replay decode module (alignd-replay-decode.so), which
// holds everything of replay that needs OpenCV's imgcodecs and videoio: video
// files (the FFmpeg backend) and image files other than binary PGM (PNG, TIFF,
// PPM, ...). ReplaySource dlopen()s it the first time it meets such an input, so
// a daemon replaying PGM or running cameras never maps those libraries (about
// 240 of them: FFmpeg, GStreamer, GDAL, ...).
//
// Images are handed back as views into memory the module owns (struct
// alignd_decoded_image), valid until the next call on the same handle or its
// close; the caller copies or converts from there. The module never throws
// across this interface and never writes to stdout or stderr itself: failures
// are return values and, where given, a message in the caller's buffer.
//
// Thread safety: a handle is used by one thread at a time; different handles
// may be used from different threads.

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

// Bumped on every incompatible change of anything below; the loader refuses a
// module whose alignd_replay_decode_abi_version() differs.
#define ALIGND_REPLAY_DECODE_ABI_VERSION 1u

// A decoded frame (transfer none: the module's memory).
typedef struct alignd_decoded_image {
  int32_t width;
  int32_t height;
  int32_t cv_type;   // the OpenCV type code, e.g. CV_8UC1, CV_16UC1, CV_8UC3 (BGR)
  size_t stride;     // bytes from one row to the next
  const void* data;  // first pixel of row 0
} alignd_decoded_image;

typedef struct alignd_video alignd_video;
typedef struct alignd_image_decoder alignd_image_decoder;

uint32_t alignd_replay_decode_abi_version(void);

// Opens a video file with OpenCV's FFmpeg backend. NULL on failure, with the
// reason in err (err_size bytes, always terminated when err_size > 0).
alignd_video* alignd_video_open(const char* path, char* err, size_t err_size);
// The video's frame rate (0 when it does not say) and frame count (-1 when it
// does not say).
void alignd_video_info(const alignd_video* video, double* fps, int64_t* frame_count);
// Decodes the next frame. 1: `out` describes it; 0: no frame (end of the
// video, or a frame that cannot be decoded).
int alignd_video_read(alignd_video* video, alignd_decoded_image* out);
void alignd_video_close(alignd_video* video);

alignd_image_decoder* alignd_image_decoder_create(void);
// Decodes one image file as stored (cv::IMREAD_UNCHANGED: depth and channels
// as in the file, colour as BGR/BGRA). 1: `out` describes it; 0: missing,
// not an image, or corrupt.
int alignd_image_decode(alignd_image_decoder* decoder, const char* path, alignd_decoded_image* out);
void alignd_image_decoder_destroy(alignd_image_decoder* decoder);

#ifdef __cplusplus
}  // extern "C"
#endif
