#pragma once

#include <atomic>
#include <type_traits>

namespace alignd {

// A statistic that one thread writes and any thread reads (health, the run
// summary): a relaxed atomic that copies by value. A struct of them is a
// stage's statistics and, copied, its snapshot: each field is loaded once
// (the fields are not read as one transaction, which counters do not need).
// Adding a counter to a stage is one line in its struct.
//
// Thread safety: add() and set() from the writing thread (add() from several
// threads too: it is an atomic read-modify-write); everything else from any
// thread. Lock-free for the arithmetic types, enums and bool used here.
template <typename T>
class RelaxedValue {
  static_assert(std::is_trivially_copyable_v<T>);

 public:
  RelaxedValue() = default;
  RelaxedValue(T value) : v_(value) {}  // NOLINT(google-explicit-constructor): a value type
  RelaxedValue(const RelaxedValue& other) : v_(other.load()) {}
  RelaxedValue& operator=(const RelaxedValue& other) {
    set(other.load());
    return *this;
  }

  T load() const { return v_.load(std::memory_order_relaxed); }
  void set(T value) { v_.store(value, std::memory_order_relaxed); }
  void add(T delta) requires std::is_integral_v<T> {
    v_.fetch_add(delta, std::memory_order_relaxed);
  }
  // Sets the value and returns the one it replaces.
  T exchange(T value) { return v_.exchange(value, std::memory_order_relaxed); }

 private:
  std::atomic<T> v_{};
};

}  // namespace alignd
