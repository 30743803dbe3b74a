#include "drivers/replay/pgm_reader.h"

#include <fcntl.h>
#include <unistd.h>

#include <bit>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstdint>
#include <cstring>
#include <system_error>

namespace alignd {

namespace {

constexpr std::size_t kHeaderBytes = 1024;

bool isSpace(char c) {
  return std::isspace(static_cast<unsigned char>(c)) != 0;
}

}  // namespace

PgmReader::~PgmReader() {
  close();
}

void PgmReader::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

PgmReader::Kind PgmReader::open(const char* path) {
  close();
  error_.clear();
  width_ = height_ = maxval_ = 0;
  fd_ = ::open(path, O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) {
    error_ = std::string("cannot be opened: ") + std::generic_category().message(errno);
    return Kind::kBad;
  }
  char head[kHeaderBytes];
  ssize_t got = -1;
  do {
    got = ::pread(fd_, head, sizeof head, 0);
  } while (got < 0 && errno == EINTR);
  if (got < 0) {
    error_ = std::string("cannot be read: ") + std::generic_category().message(errno);
    return Kind::kBad;
  }
  const std::size_t n = static_cast<std::size_t>(got);
  if (n < 2 || head[0] != 'P' || head[1] < '1' || head[1] > '7') return Kind::kNotPnm;
  if (head[1] != '5') return Kind::kOtherPnm;

  // P5 <ws> width <ws> height <ws> maxval <one ws> pixels; '#' comments run to
  // the end of their line and may stand wherever whitespace may.
  long fields[3] = {};
  std::size_t pos = 2;
  for (int k = 0; k < 3; ++k) {
    const std::size_t before = pos;
    while (pos < n && (isSpace(head[pos]) || head[pos] == '#')) {
      if (head[pos] == '#') {
        while (pos < n && head[pos] != '\n' && head[pos] != '\r') ++pos;
      } else {
        ++pos;
      }
    }
    if (pos == before || pos >= n) {
      if (n == sizeof head) return Kind::kOtherPnm;  // a header longer than ours: leave it
      error_ = pos >= n ? "is truncated (its PGM header ends early)"
                        : "has a malformed PGM header (no whitespace before field " +
                              std::to_string(k + 1) + ")";
      return Kind::kBad;
    }
    const auto [end, ec] = std::from_chars(head + pos, head + n, fields[k]);
    if (ec != std::errc() || end == head + pos) {
      error_ = "has a malformed PGM header (field " + std::to_string(k + 1) + " is not a number)";
      return Kind::kBad;
    }
    pos = static_cast<std::size_t>(end - head);
    if (pos >= n) {
      if (n == sizeof head) return Kind::kOtherPnm;
      error_ = "is truncated (its PGM header ends early)";
      return Kind::kBad;
    }
  }
  if (!isSpace(head[pos])) {
    error_ = "has a malformed PGM header (no whitespace after the maxval)";
    return Kind::kBad;
  }
  if (fields[0] < 1 || fields[1] < 1 || fields[0] > 65536 || fields[1] > 65536 || fields[2] < 1 ||
      fields[2] > 65535) {
    error_ = "has a PGM header out of range (" + std::to_string(fields[0]) + "x" +
             std::to_string(fields[1]) + ", maxval " + std::to_string(fields[2]) + ")";
    return Kind::kBad;
  }
  if (fields[2] != 255 && fields[2] != 65535) return Kind::kOtherPnm;
  width_ = static_cast<int>(fields[0]);
  height_ = static_cast<int>(fields[1]);
  maxval_ = static_cast<int>(fields[2]);
  dataOffset_ = pos + 1;
  return Kind::kPgm;
}

bool PgmReader::readInto(cv::Mat& dst) {
  if (fd_ < 0 || maxval_ == 0 || dst.cols != width_ || dst.rows != height_ ||
      dst.type() != cvType() || !dst.isContinuous()) {
    error_ = "cannot be read into a buffer of another size or type";
    return false;
  }
  const std::size_t bytes = dst.total() * dst.elemSize();
  std::size_t done = 0;
  while (done < bytes) {
    const ssize_t r =
        ::pread(fd_, dst.data + done, bytes - done, static_cast<off_t>(dataOffset_ + done));
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) {
      error_ = std::string("cannot be read: ") + std::generic_category().message(errno);
      return false;
    }
    if (r == 0) {
      error_ = "is truncated (" + std::to_string(done) + " of " + std::to_string(bytes) +
               " pixel bytes)";
      return false;
    }
    done += static_cast<std::size_t>(r);
  }
  close();
  if (maxval_ > 255 && std::endian::native == std::endian::little) {
    // PGM stores 16-bit samples most significant byte first.
    auto* p = reinterpret_cast<std::uint16_t*>(dst.data);
    for (std::size_t k = 0; k < dst.total(); ++k) {
      p[k] = static_cast<std::uint16_t>((p[k] >> 8) | (p[k] << 8));
    }
  }
  return true;
}

}  // namespace alignd
