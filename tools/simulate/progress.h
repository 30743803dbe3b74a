#pragma once
// A progress counter for the tools' long loops: on a terminal one line
// redrawn with a carriage return; otherwise (a log file, a pipe, ctest) one
// line every `every` steps and at the last, so that a log reads as lines
// instead of thousands of redraws on one.
#include <unistd.h>

#include <cstdarg>
#include <cstdio>

namespace alignd::sim {

class ProgressLine {
 public:
  explicit ProgressLine(std::FILE* out = stdout, int every = 50)
      : out_(out), terminal_(::isatty(::fileno(out)) == 1), every_(every > 0 ? every : 1) {}
  ProgressLine(const ProgressLine&) = delete;
  ProgressLine& operator=(const ProgressLine&) = delete;
  ~ProgressLine() { finish(); }

  // Step `done` (1-based) of `total`; the text is printf's.
  [[gnu::format(printf, 4, 5)]] void step(int done, int total, const char* format, ...) {
    if (!terminal_ && done != 1 && done % every_ != 0 && done != total) return;
    std::va_list args;
    va_start(args, format);
    if (terminal_) std::fputc('\r', out_);
    std::vfprintf(out_, format, args);
    va_end(args);
    if (terminal_) {
      open_ = true;
    } else {
      std::fputc('\n', out_);
    }
    std::fflush(out_);
  }

  // Ends the redrawn line (nothing to do off a terminal).
  void finish() {
    if (open_) std::fputc('\n', out_);
    open_ = false;
    std::fflush(out_);
  }

 private:
  std::FILE* out_;
  bool terminal_;
  int every_;
  bool open_ = false;
};

}  // namespace alignd::sim
