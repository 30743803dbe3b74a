#include "daemon/telemetry/pose_history.h"

#include <cmath>
#include <ctime>
#include <numbers>
#include <variant>

namespace alignd {
namespace {

constexpr std::int64_t kMsNs = 1'000'000;
// ALTITUDE.time_usec below this is time since boot (10^15 µs is 31 years).
constexpr std::uint64_t kUtcThresholdUs = 1'000'000'000'000'000;
// A UTC time beyond this (the year 5138) is not one; nor is an ALTITUDE time
// more than a day from the latest SYSTEM_TIME. Both keep the arithmetic below
// within 64 bits whatever a packet holds.
constexpr std::uint64_t kMaxUtcUs = 100'000'000'000'000'000;
constexpr std::int64_t kDayUs = 86'400'000'000;

void bump(std::atomic<std::uint64_t>& counter) {
  counter.store(counter.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
}

std::int64_t clockNs(clockid_t id) {
  timespec ts{};
  clock_gettime(id, &ts);
  return std::int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

double wrapAngle(double a) {
  constexpr double kPi = std::numbers::pi;
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}

// The samples on either side of boot time t: *before is the newest with
// bootNs <= t, *after the one after it (if held). False when no held sample
// is at or before t. A search during which the writer overwrote a slot it
// read (a reader preempted for a whole ring's worth of samples) starts again
// on the new contents, at most a few times.
template <typename T, std::size_t N>
bool bracketOnce(const SeqlockRing<T, N>& ring, std::int64_t t, T* before, T* after, bool* hasAfter,
                 bool* raced) {
  const std::uint64_t count = ring.count();
  if (count == 0) return false;
  // Keep clear of the slot the writer may be overwriting.
  const std::uint64_t lo = count > N - 1 ? count - (N - 1) : 0;
  const std::uint64_t hi = count - 1;
  T sample;
  // Newest first: the common query is near now.
  if (!ring.read(hi, &sample)) {
    *raced = true;
    return false;
  }
  if (sample.bootNs <= t) {
    *before = sample;
    *hasAfter = false;
    return true;
  }
  // Binary search for the newest sample at or before t in [lo, hi).
  bool found = false;
  std::uint64_t best = 0;
  std::uint64_t l = lo, h = hi;
  while (l < h) {
    const std::uint64_t mid = l + (h - l) / 2;
    if (!ring.read(mid, &sample)) {
      *raced = true;
      return false;
    }
    if (sample.bootNs <= t) {
      found = true;
      best = mid;
      *before = sample;
      l = mid + 1;
    } else {
      h = mid;
    }
  }
  if (!found) return false;
  *hasAfter = ring.read(best + 1, after);
  if (!*hasAfter) *raced = true;
  return *hasAfter;
}

template <typename T, std::size_t N>
bool bracket(const SeqlockRing<T, N>& ring, std::int64_t t, T* before, T* after, bool* hasAfter) {
  for (int attempt = 0; attempt < 4; ++attempt) {
    bool raced = false;
    if (bracketOnce(ring, t, before, after, hasAfter, &raced)) return true;
    if (!raced) return false;
  }
  return false;
}

double lerp(double a, double b, double f) {
  return a + (b - a) * f;
}

template <typename T>
double fraction(const T& a, const T& b, std::int64_t t) {
  const std::int64_t span = b.bootNs - a.bootNs;
  if (span <= 0) return 0;
  return static_cast<double>(t - a.bootNs) / static_cast<double>(span);
}

}  // namespace

PoseHistory::PoseHistory(const Options& options)
    : options_(options), clock_(options.clockWindowNs) {}

void PoseHistory::observeBoot(std::int64_t receiptNs, std::int64_t bootNs) {
  const std::uint64_t resets = clock_.resets();
  clock_.observe(receiptNs, bootNs);
  if (clock_.resets() != resets) bump(stats_.clockResets);
  stats_.clockOffsetNs.store(clock_.offsetNs(), std::memory_order_relaxed);
}

void PoseHistory::onMessage(const mavlink::Message& message) {
  using namespace mavlink;
  const std::int64_t receipt = message.receiptNs;
  if (const auto* m = std::get_if<GlobalPositionInt>(&message.payload)) {
    const std::int64_t boot = std::int64_t{m->timeBootMs} * kMsNs;
    observeBoot(receipt, boot);
    positions_.push({boot, m->lat * 1e-7, m->lon * 1e-7, m->alt * 1e-3, m->relativeAlt * 1e-3,
                     m->vx * 0.01f, m->vy * 0.01f, m->vz * 0.01f, 0.0f});
    bump(stats_.positions);
    stats_.newestBootNs.store(boot, std::memory_order_relaxed);
  } else if (const auto* a = std::get_if<Attitude>(&message.payload)) {
    const std::int64_t boot = std::int64_t{a->timeBootMs} * kMsNs;
    observeBoot(receipt, boot);
    attitudes_.push({boot, a->roll, a->pitch, a->yaw, 0.0f});
    bump(stats_.attitudes);
    stats_.newestBootNs.store(boot, std::memory_order_relaxed);
  } else if (const auto* d = std::get_if<DistanceSensor>(&message.payload)) {
    const std::int64_t boot = std::int64_t{d->timeBootMs} * kMsNs;
    observeBoot(receipt, boot);
    if (d->orientation != kOrientationDownward) {
      bump(stats_.notDownward);
    } else if (d->currentDistance < d->minDistance || d->currentDistance > d->maxDistance) {
      bump(stats_.rangefinderOutOfRange);
    } else {
      rangefinder_.push({boot, d->currentDistance * 0.01});
      bump(stats_.rangefinder);
    }
  } else if (const auto* s = std::get_if<SystemTime>(&message.payload)) {
    const std::int64_t boot = std::int64_t{s->timeBootMs} * kMsNs;
    observeBoot(receipt, boot);
    if (s->timeUnixUs >= kMaxUtcUs) {
      bump(stats_.untimed);
    } else if (s->timeUnixUs != 0) {
      // The host's UTC when the autopilot's clock read boot.
      const std::int64_t hostAtBoot = clock_.toHost(boot);
      const std::int64_t hostUtcNs =
          options_.receiptIsUtc ? hostAtBoot
                                : hostAtBoot + (clockNs(CLOCK_REALTIME) - clockNs(CLOCK_MONOTONIC));
      utc_.push({boot, static_cast<std::int64_t>(s->timeUnixUs),
                 static_cast<std::int64_t>(s->timeUnixUs) - hostUtcNs / 1000});
    }
  } else if (const auto* alt = std::get_if<Altitude>(&message.payload)) {
    std::int64_t boot = 0;
    if (alt->timeUs < kUtcThresholdUs) {
      boot = static_cast<std::int64_t>(alt->timeUs) * 1000;
      observeBoot(receipt, boot);
    } else {
      const AutopilotUtc u = utc();
      const std::int64_t sinceUtcUs =
          alt->timeUs < kMaxUtcUs ? static_cast<std::int64_t>(alt->timeUs) - u.utcUs : kDayUs;
      if (!u.valid || sinceUtcUs >= kDayUs || sinceUtcUs <= -kDayUs) {
        bump(stats_.untimed);
        return;
      }
      boot = u.bootNs + sinceUtcUs * 1000;
    }
    if (std::isfinite(alt->bottomClearance) && alt->bottomClearance >= 0) {
      bottomClearance_.push({boot, alt->bottomClearance});
      bump(stats_.bottomClearance);
    }
  } else if (const auto* t = std::get_if<TerrainReport>(&message.payload)) {
    if (!clock_.valid()) {
      bump(stats_.untimed);
      return;
    }
    terrain_.push({clock_.toBoot(receipt), t->currentHeight});
    bump(stats_.terrain);
  }
}

Pose PoseHistory::poseAt(std::int64_t hostNs) const {
  Pose pose;
  pose.hostNs = hostNs;
  const std::int64_t t = hostToBoot(hostNs);
  bool hasAfter = false;

  PositionSample p0{}, p1{};
  if (bracket(positions_, t, &p0, &p1, &hasAfter)) {
    pose.hasPosition = true;
    pose.positionAgeNs = t - p0.bootNs;
    const double f = hasAfter ? fraction(p0, p1, t) : 0.0;
    if (!hasAfter) p1 = p0;
    pose.latDeg = lerp(p0.latDeg, p1.latDeg, f);
    pose.lonDeg = lerp(p0.lonDeg, p1.lonDeg, f);
    pose.altMslM = lerp(p0.altMslM, p1.altMslM, f);
    pose.altRelativeM = lerp(p0.altRelativeM, p1.altRelativeM, f);
    pose.velocityNorthMs = lerp(p0.vn, p1.vn, f);
    pose.velocityEastMs = lerp(p0.ve, p1.ve, f);
    pose.velocityDownMs = lerp(p0.vd, p1.vd, f);
  }
  AttitudeSample a0{}, a1{};
  if (bracket(attitudes_, t, &a0, &a1, &hasAfter)) {
    pose.hasAttitude = true;
    pose.attitudeAgeNs = t - a0.bootNs;
    const double f = hasAfter ? fraction(a0, a1, t) : 0.0;
    if (!hasAfter) a1 = a0;
    pose.rollRad = wrapAngle(a0.roll + wrapAngle(double{a1.roll} - a0.roll) * f);
    pose.pitchRad = wrapAngle(a0.pitch + wrapAngle(double{a1.pitch} - a0.pitch) * f);
    pose.yawRad = wrapAngle(a0.yaw + wrapAngle(double{a1.yaw} - a0.yaw) * f);
  }
  const auto scalar = [&](const SeqlockRing<ScalarSample, kCapacity>& ring, bool* has,
                          double* value, std::int64_t* age) {
    ScalarSample s0{}, s1{};
    bool after = false;
    if (!bracket(ring, t, &s0, &s1, &after)) return;
    *has = true;
    *age = t - s0.bootNs;
    *value = after ? lerp(s0.value, s1.value, fraction(s0, s1, t)) : s0.value;
  };
  scalar(rangefinder_, &pose.hasRangefinder, &pose.rangefinderM, &pose.rangefinderAgeNs);
  scalar(bottomClearance_, &pose.hasBottomClearance, &pose.bottomClearanceM,
         &pose.bottomClearanceAgeNs);
  scalar(terrain_, &pose.hasTerrainHeight, &pose.terrainHeightM, &pose.terrainHeightAgeNs);
  return pose;
}

AutopilotUtc PoseHistory::utc() const {
  const std::uint64_t count = utc_.count();
  UtcSample s{};
  if (count == 0 || !utc_.read(count - 1, &s)) return {};
  return {true, s.utcUs, s.bootNs, s.minusHostUs};
}

std::int64_t PoseHistory::lastSampleAgeNs(std::int64_t nowNs) const {
  if (stats_.positions.load(std::memory_order_relaxed) == 0 &&
      stats_.attitudes.load(std::memory_order_relaxed) == 0) {
    return -1;
  }
  return hostToBoot(nowNs) - stats_.newestBootNs.load(std::memory_order_relaxed);
}

}  // namespace alignd
