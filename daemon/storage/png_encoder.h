#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace alignd {

// Encodes images as PNG through libpng, into a buffer kept across calls. libpng
// and zlib take their state (the write and info structs, row buffers, the
// deflate window and hash chains) from a bump arena kept across images too,
// released whole when the image is done: after the first image of a size and
// level nothing is allocated per image. A request beyond the arena is served
// by malloc() and makes the next image's arena large enough.
//
// Accepts 8-bit and 16-bit mono (PNG grey; 16-bit samples are written
// big-endian, as PNG requires, by libpng's byte swap on its own row copy: the
// image is never modified) and 8-bit three-channel BGR (PNG RGB). Rows may be
// strided (ROIs). A libpng error ends the image: encode() returns false and
// error() says why; the buffer's content is then meaningless.
//
// Thread safety: not thread-safe; one thread per encoder. Ownership: encode()
// borrows the image for the duration of the call; data() stays valid until the
// next encode().
class PngEncoder {
 public:
  // `level`: zlib level 0..9 (0 = stored, 1 = fastest, 9 = smallest).
  bool encode(const cv::Mat& image, int level);

  const std::uint8_t* data() const { return buffer_.data(); }
  std::size_t size() const { return size_; }
  // Why the last encode() failed ("" after a success).
  const std::string& error() const { return error_; }

  // libpng's callbacks (C linkage contexts): append to the buffer, record an error.
  void append(const std::uint8_t* bytes, std::size_t n, bool* failed);
  void setError(const char* message);
  // libpng's memory callbacks: from the arena, else malloc(); nullptr when out of memory.
  void* allocate(std::size_t n);
  void release(void* p);

  // Bytes libpng and zlib took for the last image, and how many of their
  // requests the arena could not serve (tests).
  std::size_t lastImageBytes() const { return demand_; }
  std::size_t lastImageSpills() const { return spills_; }

 private:
  static constexpr std::size_t kAlign = alignof(std::max_align_t);

  std::unique_ptr<std::max_align_t[]> arena_;
  std::size_t arenaBytes_ = 0;
  std::size_t used_ = 0;    // of the arena, this image
  std::size_t demand_ = 0;  // requested this image (arena and malloc)
  std::size_t spills_ = 0;  // requests served by malloc this image
  std::size_t wanted_ = 0;  // the largest demand of an image so far

  std::vector<std::uint8_t> buffer_;
  std::size_t size_ = 0;
  std::string error_;
};

}  // namespace alignd
