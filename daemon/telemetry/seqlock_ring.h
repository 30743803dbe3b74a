#pragma once

#include <array>
#include <atomic>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace alignd {

// A fixed ring of the latest `Capacity` samples of one writer, read by any
// number of readers that never block, never allocate and never make the
// writer wait.
//
// Invariant: sample n (0, 1, 2, ...) lives in slot n % Capacity; the slot's
// sequence is 2n+1 while the writer fills it and 2n+2 once it is complete.
// A reader that sees the same even sequence 2n+2 before and after copying
// the slot has sample n whole. The payload is kept in atomic
// words: the writer stores each word with release after marking the slot
// odd, the reader loads each with acquire before re-reading the sequence, so
// a reader that saw any new word also sees the odd mark (no stand-alone
// fences, which ThreadSanitizer does not model). On x86 these are plain
// moves; on arm64 ldar/stlr.
//
// Thread safety: push() from one thread; read(), count() from any threads.
template <typename T, std::size_t Capacity>
class SeqlockRing {
  static_assert(std::is_trivially_copyable_v<T>);
  static_assert(Capacity >= 2 && (Capacity & (Capacity - 1)) == 0, "a power of two");
  static constexpr std::size_t kWords = (sizeof(T) + 7) / 8;

 public:
  static constexpr std::size_t capacity() { return Capacity; }

  void push(const T& value) {
    const std::uint64_t n = count_.load(std::memory_order_relaxed);
    Slot& slot = slots_[n % Capacity];
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), &value, sizeof(T));
    slot.sequence.store(2 * n + 1, std::memory_order_relaxed);
    for (std::size_t i = 0; i < kWords; ++i)
      slot.words[i].store(words[i], std::memory_order_release);
    slot.sequence.store(2 * n + 2, std::memory_order_release);
    count_.store(n + 1, std::memory_order_release);
  }

  // Samples pushed so far (the next sample's number).
  std::uint64_t count() const { return count_.load(std::memory_order_acquire); }

  // Copies sample n into *out; false if it is not there (not yet pushed,
  // overwritten, or being overwritten right now).
  bool read(std::uint64_t n, T* out) const {
    const Slot& slot = slots_[n % Capacity];
    const std::uint64_t before = slot.sequence.load(std::memory_order_acquire);
    if (before != 2 * n + 2) return false;
    std::array<std::uint64_t, kWords> words;
    for (std::size_t i = 0; i < kWords; ++i)
      words[i] = slot.words[i].load(std::memory_order_acquire);
    if (slot.sequence.load(std::memory_order_relaxed) != before) return false;
    std::memcpy(out, words.data(), sizeof(T));
    return true;
  }

 private:
  struct Slot {
    std::atomic<std::uint64_t> sequence{0};
    std::array<std::atomic<std::uint64_t>, kWords> words{};
  };
  std::array<Slot, Capacity> slots_{};
  alignas(64) std::atomic<std::uint64_t> count_{0};
};

}  // namespace alignd
