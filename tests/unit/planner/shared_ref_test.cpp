#include "daemon/core/shared_ref.h"

#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace alignd {
namespace {

struct Counted final : Retired {
  explicit Counted(int* deleted) : deleted_(deleted) {}
  ~Counted() override { ++*deleted_; }
  int* deleted_;
};

// The last reference retires the object; only freeRetired() deletes it.
TEST(SharedRef, LastReferenceRetiresAndOnlyTheOwnerFrees) {
  int deleted = 0;
  RetireList list;
  auto a = SharedRef<const Counted>::adopt(new Counted(&deleted), list);
  SharedRef<const Counted> b = a;
  a.reset();
  EXPECT_TRUE(list.empty());
  EXPECT_EQ(b->deleted_, &deleted);
  b.reset();
  EXPECT_FALSE(list.empty());
  EXPECT_EQ(deleted, 0);
  EXPECT_EQ(list.freeRetired(), 1u);
  EXPECT_EQ(deleted, 1);
  EXPECT_TRUE(list.empty());
}

TEST(SharedRef, MovedFromHoldsNothing) {
  int deleted = 0;
  RetireList list;
  auto a = SharedRef<const Counted>::adopt(new Counted(&deleted), list);
  SharedRef<const Counted> b = std::move(a);
  EXPECT_FALSE(a);  // NOLINT(bugprone-use-after-move): what is tested
  EXPECT_TRUE(b);
  b = SharedRef<const Counted>{};
  EXPECT_EQ(list.freeRetired(), 1u);
  EXPECT_EQ(deleted, 1);
}

// Copies dropped on several threads at once: exactly one retires the object.
TEST(SharedRef, ConcurrentDropsRetireOnce) {
  for (int round = 0; round < 50; ++round) {
    int deleted = 0;
    RetireList list;
    std::vector<SharedRef<const Counted>> refs;
    {
      auto first = SharedRef<const Counted>::adopt(new Counted(&deleted), list);
      for (int i = 0; i < 4; ++i) refs.push_back(first);
    }
    std::vector<std::thread> threads;
    for (auto& r : refs) threads.emplace_back([&r] { r.reset(); });
    for (auto& t : threads) t.join();
    EXPECT_EQ(list.freeRetired(), 1u);
    EXPECT_EQ(deleted, 1);
  }
}

}  // namespace
}  // namespace alignd
