#pragma once

#include <cstddef>
#include <cstdint>

#include <opencv2/core/mat.hpp>

namespace alignd {

// The V4L2 pixel formats the V4L2 source accepts, and what each becomes in a
// pool frame:
//   kGrey            8-bit luma                           -> CV_8UC1
//   kY10 kY12 kY16   16-bit little-endian words, LSB-aligned (a Y10 pixel is
//                    0..1023 in the low bits)              -> CV_16UC1, values kept
//   kYuyv kUyvy      packed 4:2:2, luma only               -> CV_8UC1
enum class PixelLayout : std::uint8_t { kGrey, kY10, kY12, kY16, kYuyv, kUyvy };

// Name as in configs and messages ("GREY", "Y10", "Y12", "Y16", "YUYV", "UYVY").
const char* toString(PixelLayout layout);
// Parses a name as above (case-sensitive); false when unknown.
bool parsePixelLayout(const char* name, PixelLayout* out);
// The V4L2 fourcc of a layout (V4L2_PIX_FMT_*).
std::uint32_t fourccOf(PixelLayout layout);
// CV_8UC1 or CV_16UC1.
int cvTypeOf(PixelLayout layout);
// Bytes one row of `width` pixels takes in the device buffer, without padding.
std::size_t packedRowBytes(PixelLayout layout, int width);

// Copies one device image (rows `bytesPerLine` apart, `bytes` long) into `dst`,
// whose size and type are those of the stream. 16-bit formats are masked to
// their bit depth (the padding bits are defined as zero; a device that sets
// them would otherwise make values out of range). Returns false, leaving `dst`
// partly written, when `bytes` is too short for the image.
//
// Hot path: no allocation, no exceptions. Thread safety: reentrant.
bool unpackImage(PixelLayout layout, const std::uint8_t* src, std::size_t bytes,
                 std::size_t bytesPerLine, cv::Mat& dst);

}  // namespace alignd
