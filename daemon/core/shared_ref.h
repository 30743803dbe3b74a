#pragma once

#include <atomic>
#include <cstddef>
#include <utility>

namespace alignd {

class RetireList;

// Base of an object that frame sets share across threads (a set's maps) and
// whose last reference must not free it: the thread that drops the last
// reference only pushes it onto its RetireList (lock-free, no allocation), and
// the list's owner frees it on a thread of its choosing. So a real-time thread
// can take, copy and drop references without running a destructor or free().
class Retired {
 public:
  virtual ~Retired() = default;

 protected:
  Retired() = default;
  Retired(const Retired&) = delete;
  Retired& operator=(const Retired&) = delete;

 private:
  friend class RetireList;
  template <typename T>
  friend class SharedRef;
  mutable std::atomic<int> refs_{0};
  mutable RetireList* list_ = nullptr;
  mutable const Retired* next_ = nullptr;  // in the list once retired
};

// Objects whose last reference has gone, waiting to be freed.
//
// Thread safety: push() from any thread (lock-free: a Treiber stack that is
// only ever emptied as a whole, so no ABA); freeRetired() and the destructor
// from the owner's thread only. Must outlive every SharedRef of its objects.
class RetireList {
 public:
  RetireList() = default;
  RetireList(const RetireList&) = delete;
  RetireList& operator=(const RetireList&) = delete;
  ~RetireList() { freeRetired(); }

  void push(const Retired* object) {
    const Retired* head = head_.load(std::memory_order_relaxed);
    do {
      object->next_ = head;
    } while (!head_.compare_exchange_weak(head, object, std::memory_order_release,
                                          std::memory_order_relaxed));
  }
  // Frees everything retired so far; returns how many.
  std::size_t freeRetired() {
    const Retired* o = head_.exchange(nullptr, std::memory_order_acquire);
    std::size_t n = 0;
    while (o != nullptr) {
      const Retired* next = o->next_;
      delete o;
      o = next;
      ++n;
    }
    return n;
  }
  bool empty() const { return head_.load(std::memory_order_relaxed) == nullptr; }

 private:
  std::atomic<const Retired*> head_{nullptr};
};

// A counted reference to a Retired object (T derives from Retired; T may be
// incomplete where a reference is only copied, moved or dropped). Copying
// costs one atomic increment, never an allocation.
//
// Thread safety: one SharedRef is used by one thread at a time; copies of it
// may live on any threads.
template <typename T>
class SharedRef {
 public:
  SharedRef() = default;
  // Takes `object` (transfer full): `list` gets it when the last reference goes.
  static SharedRef adopt(T* object, RetireList& list) {
    SharedRef r;
    if (object == nullptr) return r;
    const Retired* base = object;
    base->list_ = &list;
    base->refs_.store(1, std::memory_order_relaxed);
    r.p_ = base;
    return r;
  }
  SharedRef(const SharedRef& other) : p_(other.p_) {
    if (p_ != nullptr) p_->refs_.fetch_add(1, std::memory_order_relaxed);
  }
  SharedRef(SharedRef&& other) noexcept : p_(std::exchange(other.p_, nullptr)) {}
  SharedRef& operator=(SharedRef other) noexcept {
    std::swap(p_, other.p_);
    return *this;
  }
  ~SharedRef() { reset(); }

  void reset() {
    const Retired* p = std::exchange(p_, nullptr);
    if (p != nullptr && p->refs_.fetch_sub(1, std::memory_order_acq_rel) == 1) p->list_->push(p);
  }
  T* get() const { return static_cast<T*>(p_); }
  T* operator->() const { return get(); }
  T& operator*() const { return *get(); }
  explicit operator bool() const { return p_ != nullptr; }

 private:
  const Retired* p_ = nullptr;
};

}  // namespace alignd
