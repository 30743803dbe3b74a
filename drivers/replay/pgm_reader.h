#pragma once

#include <cstddef>
#include <string>

#include <opencv2/core.hpp>

namespace alignd {

// Reads binary PGM (P5) frames with maxval 255 (8-bit) or 65535 (16-bit) by
// hand: no OpenCV imgcodecs, and no allocation per frame (cv::imread makes about
// 50). '#' comments in the header are allowed. Everything else (ASCII PGM, PPM,
// other maxvals, other formats) is left to the replay decoder module.
//
// Thread safety: not thread-safe; one thread per reader. Holds the file open
// from open() until the next open() or its destruction.
class PgmReader {
 public:
  enum class Kind {
    kPgm,       // a binary PGM this reader reads: width()/height()/cvType() say what
    kOtherPnm,  // a Netpbm file this reader leaves to the decoder (P1-P4, P6, P7, another maxval)
    kNotPnm,    // no Netpbm magic: another format, or not an image
    kBad,       // cannot be opened, or a P5 header that is malformed: error() says why
  };

  PgmReader() = default;
  ~PgmReader();
  PgmReader(const PgmReader&) = delete;
  PgmReader& operator=(const PgmReader&) = delete;

  Kind open(const char* path);
  int width() const { return width_; }
  int height() const { return height_; }
  int cvType() const { return maxval_ > 255 ? CV_16UC1 : CV_8UC1; }
  // Reads the pixels of a kPgm file into `dst`, which must be continuous and of
  // width() x height() and cvType(). False (error() says why) when the file is
  // shorter than its header says, or cannot be read.
  bool readInto(cv::Mat& dst);
  // Why open() returned kBad or readInto() false, e.g. "is truncated (...)".
  const std::string& error() const { return error_; }

 private:
  void close();
  int fd_ = -1;
  int width_ = 0;
  int height_ = 0;
  int maxval_ = 0;
  std::size_t dataOffset_ = 0;
  std::string error_;
};

}  // namespace alignd
