#include "drivers/v4l2/pixel_unpack.h"

#include <linux/videodev2.h>

#include <cstring>

namespace alignd {

namespace {

struct LayoutEntry {
  PixelLayout layout;
  const char* name;
  std::uint32_t fourcc;
};

constexpr LayoutEntry kLayouts[] = {
    {PixelLayout::kGrey, "GREY", V4L2_PIX_FMT_GREY},
    {PixelLayout::kY10, "Y10", V4L2_PIX_FMT_Y10},
    {PixelLayout::kY12, "Y12", V4L2_PIX_FMT_Y12},
    {PixelLayout::kY16, "Y16", V4L2_PIX_FMT_Y16},
    {PixelLayout::kYuyv, "YUYV", V4L2_PIX_FMT_YUYV},
    {PixelLayout::kUyvy, "UYVY", V4L2_PIX_FMT_UYVY},
};

void copyMasked16(const std::uint8_t* src, std::uint16_t* dst, int width, std::uint16_t mask) {
  for (int x = 0; x < width; ++x) {
    // Little-endian on the wire whatever the host order.
    const auto v = static_cast<std::uint16_t>(src[2 * x] | (src[2 * x + 1] << 8));
    dst[x] = static_cast<std::uint16_t>(v & mask);
  }
}

void copyLuma(const std::uint8_t* src, std::uint8_t* dst, int width, int offset) {
  const std::uint8_t* s = src + offset;
  for (int x = 0; x < width; ++x) dst[x] = s[2 * x];
}

}  // namespace

const char* toString(PixelLayout layout) {
  for (const auto& e : kLayouts) {
    if (e.layout == layout) return e.name;
  }
  return "?";
}

bool parsePixelLayout(const char* name, PixelLayout* out) {
  for (const auto& e : kLayouts) {
    if (std::strcmp(e.name, name) == 0) {
      *out = e.layout;
      return true;
    }
  }
  return false;
}

std::uint32_t fourccOf(PixelLayout layout) {
  for (const auto& e : kLayouts) {
    if (e.layout == layout) return e.fourcc;
  }
  return 0;
}

int cvTypeOf(PixelLayout layout) {
  switch (layout) {
    case PixelLayout::kY10:
    case PixelLayout::kY12:
    case PixelLayout::kY16:
      return CV_16UC1;
    default:
      return CV_8UC1;
  }
}

std::size_t packedRowBytes(PixelLayout layout, int width) {
  return layout == PixelLayout::kGrey ? static_cast<std::size_t>(width)
                                      : static_cast<std::size_t>(width) * 2;
}

bool unpackImage(PixelLayout layout, const std::uint8_t* src, std::size_t bytes,
                 std::size_t bytesPerLine, cv::Mat& dst) {
  const int width = dst.cols;
  const int height = dst.rows;
  const std::size_t rowBytes = packedRowBytes(layout, width);
  if (bytesPerLine < rowBytes || height <= 0) return false;
  // The last row need not carry its padding.
  const std::size_t needed = bytesPerLine * static_cast<std::size_t>(height - 1) + rowBytes;
  if (bytes < needed) return false;

  for (int y = 0; y < height; ++y) {
    const std::uint8_t* row = src + bytesPerLine * static_cast<std::size_t>(y);
    switch (layout) {
      case PixelLayout::kGrey:
        std::memcpy(dst.ptr<std::uint8_t>(y), row, rowBytes);
        break;
      case PixelLayout::kY10:
        copyMasked16(row, dst.ptr<std::uint16_t>(y), width, 0x03ff);
        break;
      case PixelLayout::kY12:
        copyMasked16(row, dst.ptr<std::uint16_t>(y), width, 0x0fff);
        break;
      case PixelLayout::kY16:
        copyMasked16(row, dst.ptr<std::uint16_t>(y), width, 0xffff);
        break;
      case PixelLayout::kYuyv:
        copyLuma(row, dst.ptr<std::uint8_t>(y), width, 0);
        break;
      case PixelLayout::kUyvy:
        copyLuma(row, dst.ptr<std::uint8_t>(y), width, 1);
        break;
    }
  }
  return true;
}

}  // namespace alignd
