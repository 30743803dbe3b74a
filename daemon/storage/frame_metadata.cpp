#include "daemon/storage/frame_metadata.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>

namespace alignd {

namespace {

// TIFF 6.0 / EXIF 2.32 / XMP part 3 tag numbers.
constexpr std::uint16_t kMake = 271;
constexpr std::uint16_t kModel = 272;
constexpr std::uint16_t kXmp = 700;
constexpr std::uint16_t kExifIfd = 34665;
constexpr std::uint16_t kGpsIfd = 34853;

constexpr std::uint16_t kExifVersion = 0x9000;
constexpr std::uint16_t kDateTimeOriginal = 0x9003;
constexpr std::uint16_t kOffsetTimeOriginal = 0x9011;
constexpr std::uint16_t kFocalLength = 0x920A;
constexpr std::uint16_t kSubSecTimeOriginal = 0x9291;
constexpr std::uint16_t kFlashpixVersion = 0xA000;
constexpr std::uint16_t kColorSpace = 0xA001;
constexpr std::uint16_t kFocalPlaneXResolution = 0xA20E;
constexpr std::uint16_t kFocalPlaneYResolution = 0xA20F;
constexpr std::uint16_t kFocalPlaneResolutionUnit = 0xA210;
constexpr std::uint16_t kColorSpaceUncalibrated = 0xFFFF;
constexpr std::uint16_t kUnitCentimetre = 3;

constexpr std::uint16_t kGpsVersionId = 0;
constexpr std::uint16_t kGpsLatitudeRef = 1;
constexpr std::uint16_t kGpsLatitude = 2;
constexpr std::uint16_t kGpsLongitudeRef = 3;
constexpr std::uint16_t kGpsLongitude = 4;
constexpr std::uint16_t kGpsAltitudeRef = 5;
constexpr std::uint16_t kGpsAltitude = 6;
constexpr std::uint16_t kGpsTimeStamp = 7;
constexpr std::uint16_t kGpsMapDatum = 18;
constexpr std::uint16_t kGpsProcessingMethod = 27;
constexpr std::uint16_t kGpsDateStamp = 29;

// Degrees as EXIF's degrees, minutes, seconds (three RATIONALs): whole degrees
// and minutes, seconds in micro-arcseconds (2.8e-10 degree).
bool addDms(TiffDirectory& d, std::uint16_t tag, double degrees) {
  constexpr std::uint64_t kPerSecond = 1000000;
  const auto total = static_cast<std::uint64_t>(std::llround(std::fabs(degrees) * 3600.0 * 1e6));
  const std::uint64_t deg = total / (3600 * kPerSecond);
  const std::uint64_t rest = total % (3600 * kPerSecond);
  const std::array<std::uint32_t, 6> words{static_cast<std::uint32_t>(deg),
                                           1,
                                           static_cast<std::uint32_t>(rest / (60 * kPerSecond)),
                                           1,
                                           static_cast<std::uint32_t>(rest % (60 * kPerSecond)),
                                           static_cast<std::uint32_t>(kPerSecond)};
  return d.addValues(tag, TiffTag::kRational, words.data(), 3);
}

}  // namespace

std::string checkTagText(const std::string& text) {
  for (char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c > 0x7E) return "only printable ASCII characters";
    if (c == '<' || c == '>' || c == '&' || c == '"' || c == '\'') {
      return std::string("no '") + ch + "' (< > & \" ' are not allowed)";
    }
  }
  if (text.size() > 200) return "at most 200 characters";
  return "";
}

const TiffExtras* TiffMetadata::build(const FrameTags& tags, std::int64_t captureUtcNs,
                                      const SetPose& pose) {
  error_ = nullptr;
  ifd0Tags_.clear();
  exif_.clear();
  gps_.clear();
  extras_ = TiffExtras{};
  extras_.tags = &ifd0Tags_;

  if (!tags.make.empty()) ifd0Tags_.addAscii(kMake, tags.make.c_str());
  if (!tags.model.empty()) ifd0Tags_.addAscii(kModel, tags.model.c_str());
  if (!buildXmp(tags, pose)) {
    error_ = "the XMP packet does not fit its buffer";
    return nullptr;
  }
  ifd0Tags_.addValues(kXmp, TiffTag::kByte, xmp_.data(),
                      static_cast<std::uint32_t>(std::strlen(xmp_.data())));

  // EXIF: the version and the two tags its baseline requires, the capture time, the optics.
  exif_.addValues(kExifVersion, TiffTag::kUndefined, "0232", 4);
  exif_.addValues(kFlashpixVersion, TiffTag::kUndefined, "0100", 4);
  exif_.add(kColorSpace, TiffTag::kShort, kColorSpaceUncalibrated);  // a NIR band: no sRGB
  std::tm utc{};
  const std::int64_t seconds = captureUtcNs / 1000000000;
  const std::time_t t = static_cast<std::time_t>(seconds);
  const bool haveTime = captureUtcNs > 0 && gmtime_r(&t, &utc) != nullptr;
  if (haveTime) {
    char text[96];  // sized so GCC can prove no truncation
    std::snprintf(text, sizeof text, "%04d:%02d:%02d %02d:%02d:%02d", utc.tm_year + 1900,
                  utc.tm_mon + 1, utc.tm_mday, utc.tm_hour, utc.tm_min, utc.tm_sec);
    exif_.addAscii(kDateTimeOriginal, text);
    exif_.addAscii(kOffsetTimeOriginal, "+00:00");
    std::snprintf(text, sizeof text, "%06lld",
                  static_cast<long long>((captureUtcNs % 1000000000) / 1000));
    exif_.addAscii(kSubSecTimeOriginal, text);
  }
  if (tags.focalLengthMm > 0.0) {
    exif_.addRationals(kFocalLength, &tags.focalLengthMm, 1, 10000);
  }
  if (tags.focalPlaneXPerMm > 0.0 && tags.focalPlaneYPerMm > 0.0) {
    const double xPerCm = tags.focalPlaneXPerMm * 10.0;
    const double yPerCm = tags.focalPlaneYPerMm * 10.0;
    exif_.addRationals(kFocalPlaneXResolution, &xPerCm, 1, 1000);
    exif_.addRationals(kFocalPlaneYResolution, &yPerCm, 1, 1000);
    exif_.add(kFocalPlaneResolutionUnit, TiffTag::kShort, kUnitCentimetre);
  }
  extras_.sub[extras_.subCount++] = {kExifIfd, &exif_};

  if (pose.hasPosition()) {
    const std::array<std::uint8_t, 4> version{2, 3, 0, 0};
    gps_.addValues(kGpsVersionId, TiffTag::kByte, version.data(), 4);
    gps_.addAscii(kGpsLatitudeRef, pose.latDeg < 0.0 ? "S" : "N");
    addDms(gps_, kGpsLatitude, pose.latDeg);
    gps_.addAscii(kGpsLongitudeRef, pose.lonDeg < 0.0 ? "W" : "E");
    addDms(gps_, kGpsLongitude, pose.lonDeg);
    if (pose.altMslM == pose.altMslM) {
      const std::uint8_t below = pose.altMslM < 0.0 ? 1 : 0;
      gps_.addValues(kGpsAltitudeRef, TiffTag::kByte, &below, 1);
      const double alt = std::fabs(pose.altMslM);
      gps_.addRationals(kGpsAltitude, &alt, 1, 1000);  // millimetres
    }
    if (haveTime) {
      const std::array<double, 3> hms{
          static_cast<double>(utc.tm_hour), static_cast<double>(utc.tm_min),
          static_cast<double>(utc.tm_sec) + static_cast<double>(captureUtcNs % 1000000000) * 1e-9};
      gps_.addRationals(kGpsTimeStamp, hms.data(), 3, 1000000);
    }
    gps_.addAscii(kGpsMapDatum, "WGS-84");
    // Required in TIFF: the position is the autopilot's GNSS one (EXIF's
    // UNDEFINED text: an 8-byte character code, then the text).
    gps_.addValues(kGpsProcessingMethod, TiffTag::kUndefined, "ASCII\0\0\0GPS", 11);
    if (haveTime) {
      char date[48];
      std::snprintf(date, sizeof date, "%04d:%02d:%02d", utc.tm_year + 1900, utc.tm_mon + 1,
                    utc.tm_mday);
      gps_.addAscii(kGpsDateStamp, date);
    }
    extras_.sub[extras_.subCount++] = {kGpsIfd, &gps_};
  }
  if (ifd0Tags_.failed() || exif_.failed() || gps_.failed()) {
    error_ = "the metadata tags do not fit their directories";
    return nullptr;
  }
  return &extras_;
}

bool TiffMetadata::buildXmp(const FrameTags& tags, const SetPose& pose) {
  char* p = xmp_.data();
  char* const end = xmp_.data() + xmp_.size();
  bool fits = true;
  auto put = [&](const char* format, auto... args) {
    if (!fits) return;
    const int n = std::snprintf(p, static_cast<std::size_t>(end - p), format, args...);
    if (n < 0 || n >= end - p) {
      fits = false;
      return;
    }
    p += n;
  };
  put("%s",
      "<?xpacket begin=\"\xEF\xBB\xBF\" id=\"W5M0MpCehiHzreSzNTczkc9d\"?>\n"
      "<x:xmpmeta xmlns:x=\"adobe:ns:meta/\">\n"
      " <rdf:RDF xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\">\n"
      "  <rdf:Description rdf:about=\"\" xmlns:Camera=\"http://pix4d.com/camera/1.0/\">\n");
  if (!tags.band.empty()) {
    put("   <Camera:BandName><rdf:Seq><rdf:li>%s</rdf:li></rdf:Seq></Camera:BandName>\n",
        tags.band.c_str());
  }
  if (tags.wavelengthNm > 0.0) {
    put("   <Camera:CentralWavelength><rdf:Seq><rdf:li>%.6g</rdf:li></rdf:Seq>"
        "</Camera:CentralWavelength>\n",
        tags.wavelengthNm);
  }
  if (!tags.rigName.empty()) put("   <Camera:RigName>%s</Camera:RigName>\n", tags.rigName.c_str());
  if (tags.rigCameraIndex >= 0) {
    put("   <Camera:RigCameraIndex>%d</Camera:RigCameraIndex>\n", tags.rigCameraIndex);
  }
  if (pose.hasAttitude()) {
    put("   <Camera:Roll>%.6f</Camera:Roll>\n   <Camera:Pitch>%.6f</Camera:Pitch>\n"
        "   <Camera:Yaw>%.6f</Camera:Yaw>\n",
        pose.rollDeg, pose.pitchDeg, pose.yawDeg);
  }
  put("%s",
      "  </rdf:Description>\n"
      " </rdf:RDF>\n"
      "</x:xmpmeta>\n"
      "<?xpacket end=\"w\"?>");
  return fits;
}

}  // namespace alignd
