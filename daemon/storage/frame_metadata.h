#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "daemon/core/set_item.h"
#include "daemon/storage/tiff_encoder.h"

namespace alignd {

// What every frame file of one camera says about where it comes from, fixed
// for a session (the config's cameras[i] and the calibration). Empty strings
// and zeros are not written.
struct FrameTags {
  std::string make;   // EXIF Make (IFD0)
  std::string model;  // EXIF Model (IFD0)
  // XMP (the Camera namespace photogrammetry tools read for multi-camera rigs,
  // http://pix4d.com/camera/1.0/): Camera:BandName, Camera:CentralWavelength,
  // Camera:RigName, Camera:RigCameraIndex.
  std::string band;
  double wavelengthNm = 0.0;
  std::string rigName;
  int rigCameraIndex = -1;  // < 0: not written
  // EXIF FocalLength (mm) and FocalPlaneX/YResolution (pixels per mm, written
  // per cm as EXIF's unit 3) of the written image's geometry; 0: unknown.
  double focalLengthMm = 0.0;
  double focalPlaneXPerMm = 0.0;
  double focalPlaneYPerMm = 0.0;
};

// Checks a text for EXIF ASCII and XML attribute use: printable ASCII without
// < > & " ' (so it needs no escaping anywhere); "" when fine, else the reason.
std::string checkTagText(const std::string& text);

// Builds the metadata of one TIFF frame file besides its image, for
// photogrammetry and GIS tools: IFD0 Make, Model and the XMP packet; the EXIF
// IFD (ExifVersion 2.32, DateTimeOriginal, SubSecTimeOriginal and
// OffsetTimeOriginal from the capture time in UTC, FocalLength, FocalPlane*);
// the GPS IFD (latitude, longitude, altitude above sea level, GPS date and
// time stamp) when the pose has a position. Fixed capacity: building
// allocates nothing.
//
// Thread safety: not thread-safe; one thread (the writer) uses one instance.
class TiffMetadata {
 public:
  // The extras for one file (valid until the next build()). captureUtcNs 0:
  // no time tags; a pose without position: no GPS IFD; without attitude: no
  // XMP attitude. Returns null when the tags do not fit (see error()).
  const TiffExtras* build(const FrameTags& tags, std::int64_t captureUtcNs, const SetPose& pose);
  const char* error() const { return error_; }

 private:
  bool buildXmp(const FrameTags& tags, const SetPose& pose);
  TiffDirectory ifd0Tags_;
  TiffDirectory exif_;
  TiffDirectory gps_;
  TiffExtras extras_;
  std::array<char, 2048> xmp_{};
  const char* error_ = nullptr;
};

}  // namespace alignd
