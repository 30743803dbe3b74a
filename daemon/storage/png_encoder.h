#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace alignd {

// Encodes images as PNG through libpng, into a buffer kept across calls: after
// the first image of a size nothing is allocated here (libpng and zlib allocate
// their own state per image, as they must).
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

 private:
  std::vector<std::uint8_t> buffer_;
  std::size_t size_ = 0;
  std::string error_;
};

}  // namespace alignd
