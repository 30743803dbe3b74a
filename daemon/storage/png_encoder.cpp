#include "daemon/storage/png_encoder.h"

#include <png.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <new>

namespace alignd {

namespace {

// libpng's error handler: records the message, then unwinds to the setjmp in
// writePng(). Warnings (e.g. about ancillary chunks) do not fail an image.
void onPngError(png_structp png, png_const_charp message) {
  static_cast<PngEncoder*>(png_get_error_ptr(png))->setError(message);
  png_longjmp(png, 1);
}

void onPngWarning(png_structp, png_const_charp) {}

void onPngWrite(png_structp png, png_bytep bytes, std::size_t n) {
  bool failed = false;
  static_cast<PngEncoder*>(png_get_io_ptr(png))->append(bytes, n, &failed);
  // png_error() longjmps: called here, outside any C++ object's lifetime.
  if (failed) png_error(png, "out of memory for the encoded image");
}

void onPngFlush(png_structp) {}

png_voidp onPngMalloc(png_structp png, png_alloc_size_t n) {
  return static_cast<PngEncoder*>(png_get_mem_ptr(png))->allocate(n);
}

void onPngFree(png_structp png, png_voidp p) {
  static_cast<PngEncoder*>(png_get_mem_ptr(png))->release(p);
}

// Encodes `image` into `self`'s buffer. A libpng error longjmps back into this
// frame, so it holds only trivially destructible locals (no C++ object may be
// skipped over), and none is modified between setjmp() and a longjmp.
bool writePng(PngEncoder* self, const cv::Mat& image, int level) {
  png_structp png = png_create_write_struct_2(PNG_LIBPNG_VER_STRING, self, onPngError, onPngWarning,
                                              self, onPngMalloc, onPngFree);
  if (png == nullptr) {
    self->setError("libpng: cannot create the write state (out of memory)");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_write_struct(&png, nullptr);
    self->setError("libpng: cannot create the info state (out of memory)");
    return false;
  }
  if (setjmp(png_jmpbuf(png)) != 0) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, self, onPngWrite, onPngFlush);
  const bool wide = image.depth() == CV_16U;
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.cols),
               static_cast<png_uint_32>(image.rows), wide ? 16 : 8,
               image.channels() == 3 ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  // libpng's adaptive filters with zlib's default strategy: what OpenCV's PNG
  // encoder asks for when given a level, so files and timings stay as before.
  png_set_compression_level(png, level);
  png_set_compression_strategy(png, Z_DEFAULT_STRATEGY);
  png_write_info(png, info);
  // Transformations apply to libpng's copy of each row, never to the image.
  if (wide && std::endian::native == std::endian::little) png_set_swap(png);
  if (image.channels() == 3) png_set_bgr(png);
  for (int y = 0; y < image.rows; ++y) png_write_row(png, image.ptr(y));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

bool PngEncoder::encode(const cv::Mat& image, int level) {
  error_.clear();
  size_ = 0;
  const int depth = image.depth();
  const int channels = image.channels();
  if (image.empty() || !((channels == 1 && (depth == CV_8U || depth == CV_16U)) ||
                         (channels == 3 && depth == CV_8U))) {
    error_ = "PNG: unsupported image (" + std::to_string(image.cols) + "x" +
             std::to_string(image.rows) + ", " + std::to_string(channels) +
             " channels, depth code " + std::to_string(depth) +
             "): 8/16-bit mono or 8-bit BGR only";
    return false;
  }
  if (level < 0 || level > 9) {
    error_ = "PNG: compression level " + std::to_string(level) + " is not 0..9";
    return false;
  }
  // Room for the image stored uncompressed (a filter byte per row, deflate's
  // block overhead, the chunks): one allocation for the first image of a size.
  const std::size_t rowBytes = static_cast<std::size_t>(image.cols) * image.elemSize();
  const std::size_t worstCase = (rowBytes + 1) * static_cast<std::size_t>(image.rows);
  const std::size_t estimate = worstCase + worstCase / 1000 + 1024;
  if (buffer_.size() < estimate) {
    try {
      buffer_.resize(estimate);
    } catch (const std::bad_alloc&) {
      error_ = "PNG: out of memory for a " + std::to_string(estimate) + "-byte buffer";
      return false;
    }
  }
  // The arena: as large as the largest image so far needed (one allocation
  // when that grows), emptied for this image.
  if (wanted_ > arenaBytes_) {
    const std::size_t bytes = (wanted_ + wanted_ / 8 + kAlign - 1) / kAlign * kAlign;
    try {
      arena_.reset();
      arenaBytes_ = 0;
      arena_ = std::make_unique<std::max_align_t[]>(bytes / kAlign);
      arenaBytes_ = bytes;
    } catch (const std::bad_alloc&) {
      // libpng's state then comes from malloc() alone.
    }
  }
  used_ = 0;
  demand_ = 0;
  spills_ = 0;
  const bool written = writePng(this, image, level);
  wanted_ = std::max(wanted_, demand_);
  if (!written) {
    if (error_.empty()) error_ = "libpng: unknown error";
    size_ = 0;
    return false;
  }
  return true;
}

void PngEncoder::append(const std::uint8_t* bytes, std::size_t n, bool* failed) {
  if (size_ + n > buffer_.size()) {
    try {
      buffer_.resize(std::max(size_ + n, buffer_.size() * 2));
    } catch (const std::bad_alloc&) {
      *failed = true;
      return;
    }
  }
  std::memcpy(buffer_.data() + size_, bytes, n);
  size_ += n;
}

void* PngEncoder::allocate(std::size_t n) {
  const std::size_t rounded = (std::max<std::size_t>(n, 1) + kAlign - 1) / kAlign * kAlign;
  demand_ += rounded;
  if (arena_ != nullptr && rounded <= arenaBytes_ - used_) {
    void* p = reinterpret_cast<std::byte*>(arena_.get()) + used_;
    used_ += rounded;
    return p;
  }
  ++spills_;
  return std::malloc(n);
}

void PngEncoder::release(void* p) {
  // Arena blocks go with the arena's next reset; others back to malloc.
  const auto b = reinterpret_cast<std::uintptr_t>(p);
  const auto a = reinterpret_cast<std::uintptr_t>(arena_.get());
  if (arena_ != nullptr && b >= a && b - a < arenaBytes_) return;
  std::free(p);
}

void PngEncoder::setError(const char* message) {
  try {
    error_ = std::string("libpng: ") + (message != nullptr ? message : "(no message)");
  } catch (...) {
    // Out of memory while reporting: the failure is still returned.
  }
}

}  // namespace alignd
