#include "daemon/storage/index_columns.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string_view>
#include <system_error>

namespace alignd {

namespace {

template <typename T>
bool appendNumber(char*& p, char* end, T v) {
  const auto r = std::to_chars(p, end, v);
  if (r.ec != std::errc()) return false;
  p = r.ptr;
  return true;
}

bool appendFixed(char*& p, char* end, double v, int precision) {
  const auto r = std::to_chars(p, end, v, std::chars_format::fixed, precision);
  if (r.ec != std::errc()) return false;
  p = r.ptr;
  return true;
}

bool appendText(char*& p, char* end, const char* s) {
  const std::size_t n = std::strlen(s);
  if (static_cast<std::size_t>(end - p) < n) return false;
  std::memcpy(p, s, n);
  p += n;
  return true;
}

bool appendChar(char*& p, char* end, char c) {
  if (p == end) return false;
  *p++ = c;
  return true;
}

// A pose value: nothing when unknown (NaN) or out of any sensible range.
bool appendPoseValue(char*& p, char* end, double v, int precision) {
  if (!std::isfinite(v) || std::fabs(v) > 1e9) return true;
  return appendFixed(p, end, v, precision);
}

// One value of a row: `camera` for the per-camera columns.
bool appendValue(char*& p, char* end, IndexField field, int camera, const IndexLayout& layout,
                 const FrameSet& set, const SetRecord& record, const FrameFileNames& files,
                 const FrameFileNames& rawFiles) {
  const bool scored = std::isfinite(record.ssim);
  char rel[64];
  switch (field) {
    case IndexField::kSeq:
      return appendNumber(p, end, set.seq);
    case IndexField::kTimestamp:
      return appendNumber(p, end, set.frames[static_cast<std::size_t>(camera)]->info.timestampNs);
    case IndexField::kDisparityPx:
      return appendFixed(p, end, record.disparityPx, 6);
    case IndexField::kDisparitySource:
      return appendText(p, end, toString(record.disparitySource));
    case IndexField::kAlignMs:
      return appendFixed(p, end, static_cast<double>(record.alignNs) / 1e6, 3);
    case IndexField::kSsim:
      return !scored || appendFixed(p, end, record.ssim, 4);
    case IndexField::kSsimScale:
      return !scored || appendNumber(p, end, static_cast<std::uint64_t>(layout.ssimScale));
    case IndexField::kQualityFlag:
      return !scored || !record.lowQuality || appendText(p, end, "low");
    case IndexField::kFile:
      std::snprintf(rel, sizeof rel, "cam%d/%s", camera, files[camera]);
      return appendText(p, end, rel);
    case IndexField::kDisparityExact:
      // Shortest text that reads back (from_chars/strtod) to the identical double.
      return appendNumber(p, end, record.disparityPx);
    case IndexField::kDisparityBaseExact:
      return appendNumber(p, end, record.mapsDisparityPx);
    case IndexField::kDisparityOffsetExact:
      return appendNumber(p, end, record.offsetPx);
    case IndexField::kRawFile:
      std::snprintf(rel, sizeof rel, "raw/cam%d/%s", camera, rawFiles[camera]);
      return appendText(p, end, rel);
    // The pose: empty when unknown; degrees to 1e-9 (0.1 mm), metres to 1 mm.
    case IndexField::kLatDeg:
      return appendPoseValue(p, end, record.pose.latDeg, 9);
    case IndexField::kLonDeg:
      return appendPoseValue(p, end, record.pose.lonDeg, 9);
    case IndexField::kAltMslM:
      return appendPoseValue(p, end, record.pose.altMslM, 3);
    case IndexField::kAltAglM:
      return appendPoseValue(p, end, record.pose.altAglM, 3);
    case IndexField::kRollDeg:
      return appendPoseValue(p, end, record.pose.rollDeg, 4);
    case IndexField::kPitchDeg:
      return appendPoseValue(p, end, record.pose.pitchDeg, 4);
    case IndexField::kYawDeg:
      return appendPoseValue(p, end, record.pose.yawDeg, 4);
    case IndexField::kTelemetryAgeMs:
      return appendPoseValue(p, end, record.pose.telemetryAgeMs, 3);
  }
  return false;
}

std::string errnoText(int err) {
  return std::error_code(err, std::generic_category()).message();
}

}  // namespace

bool hasColumn(const IndexLayout& layout, const IndexColumn& column) {
  switch (column.when) {
    case IndexColumn::When::kAlways:
      return true;
    case IndexColumn::When::kWithSsimScale:
      return layout.ssimScale > 0;
    case IndexColumn::When::kWithRaw:
      return layout.raw;
    case IndexColumn::When::kWithPose:
      return layout.pose;
  }
  return false;
}

std::string columnName(const IndexColumn& column, int camera) {
  if (!column.perCamera) return column.name;
  return column.name + std::to_string(camera) + column.suffix;
}

std::string indexHeader(const IndexLayout& layout) {
  std::string header;
  for (const IndexColumn& column : kIndexColumns) {
    if (!hasColumn(layout, column)) continue;
    for (int i = 0; i < (column.perCamera ? layout.cameras : 1); ++i) {
      if (!header.empty()) header += ',';
      header += columnName(column, i);
    }
  }
  return header + '\n';
}

std::size_t indexRowBound(const IndexLayout& layout) {
  std::size_t n = 1;  // the newline
  for (const IndexColumn& column : kIndexColumns) {
    if (!hasColumn(layout, column)) continue;
    const auto times = static_cast<std::size_t>(column.perCamera ? layout.cameras : 1);
    n += times * (column.maxChars + 1);  // each with its comma
  }
  return n;
}

std::size_t formatIndexRow(const IndexLayout& layout, const FrameSet& set, const SetRecord& record,
                           const FrameFileNames& files, const FrameFileNames& rawFiles, char* out,
                           std::size_t size) {
  char* p = out;
  char* const end = out + size;
  bool fits = true;
  bool first = true;
  for (const IndexColumn& column : kIndexColumns) {
    if (!hasColumn(layout, column)) continue;
    for (int i = 0; fits && i < (column.perCamera ? layout.cameras : 1); ++i) {
      if (!first) fits = appendChar(p, end, ',');
      first = false;
      fits = fits && appendValue(p, end, column.field, i, layout, set, record, files, rawFiles);
    }
    if (!fits) return 0;
  }
  if (!appendChar(p, end, '\n')) return 0;
  return static_cast<std::size_t>(p - out);
}

namespace {

constexpr std::size_t kFields = kIndexColumns.size();

// Where each column is in a header: one index per field (-1: absent), a list
// per camera for the per-camera fields.
struct ColumnMap {
  std::array<int, kFields> at{};
  std::array<std::vector<int>, kFields> perCamera;
  std::size_t cameras = 0;
};

std::size_t fieldIndex(IndexField f) {
  return static_cast<std::size_t>(f);
}

int findColumn(const std::vector<std::string_view>& header, const std::string& name) {
  int at = -1;
  for (std::size_t k = 0; k < header.size(); ++k) {
    if (header[k] == name) at = static_cast<int>(k);  // the last of the name
  }
  return at;
}

std::vector<std::string_view> splitFields(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  std::vector<std::string_view> f;
  std::size_t from = 0;
  for (;;) {
    const std::size_t c = line.find(',', from);
    f.push_back(line.substr(from, c == line.npos ? line.npos : c - from));
    if (c == line.npos) break;
    from = c + 1;
  }
  return f;
}

// The cameras are the columns every camera has (t_cam<i>_ns, file_cam<i>);
// the raw-frame columns are one per camera or none.
Result<ColumnMap> mapColumns(const std::vector<std::string_view>& header,
                             const std::string& where) {
  ColumnMap m;
  m.at.fill(-1);
  for (int cam = 0;; ++cam) {
    std::array<int, kFields> found{};
    int present = 0, needed = 0;
    const IndexColumn* missing = nullptr;
    for (const IndexColumn& c : kIndexColumns) {
      if (!c.perCamera || c.when != IndexColumn::When::kAlways) continue;
      ++needed;
      found[fieldIndex(c.field)] = findColumn(header, columnName(c, cam));
      if (found[fieldIndex(c.field)] >= 0) {
        ++present;
      } else if (missing == nullptr) {
        missing = &c;
      }
    }
    if (present == 0) break;
    if (present < needed) {
      return Status::error(where + " line 1: camera " + std::to_string(cam) + " has no column '" +
                           columnName(*missing, cam) + "'");
    }
    for (const IndexColumn& c : kIndexColumns) {
      if (c.perCamera && c.when == IndexColumn::When::kAlways) {
        m.perCamera[fieldIndex(c.field)].push_back(found[fieldIndex(c.field)]);
      }
    }
    ++m.cameras;
  }
  for (const IndexColumn& c : kIndexColumns) {
    if (!c.perCamera) m.at[fieldIndex(c.field)] = findColumn(header, c.name);
    if (!c.perCamera || c.when == IndexColumn::When::kAlways) continue;
    std::vector<int>& cols = m.perCamera[fieldIndex(c.field)];
    for (std::size_t cam = 0; cam < m.cameras; ++cam) {
      const int k = findColumn(header, columnName(c, static_cast<int>(cam)));
      if (k < 0) break;
      cols.push_back(k);
    }
    if (!cols.empty() && cols.size() != m.cameras) {
      return Status::error(where + " line 1: no column '" +
                           columnName(c, static_cast<int>(cols.size())) +
                           "' (the raw frame columns are one per camera or none)");
    }
  }
  for (const IndexColumn& c : kIndexColumns) {
    if (c.required && !c.perCamera && m.at[fieldIndex(c.field)] < 0) {
      return Status::error(where + " line 1: no column '" + c.name + "'");
    }
  }
  if (m.cameras == 0) return Status::error(where + " line 1: no column 't_cam0_ns'");
  return m;
}

// One line's fields into a row, in the table's order (the first bad field is
// the one named).
Status parseRow(const ColumnMap& m, const std::vector<std::string_view>& header,
                const std::vector<std::string_view>& f, const std::string& at, IndexRow& row) {
  auto field = [&](int col) { return f[static_cast<std::size_t>(col)]; };
  auto bad = [&](int col) {
    return Status::error(at + ": field '" + std::string(header[static_cast<std::size_t>(col)]) +
                         "' value '" + std::string(field(col)) + "' is not a number");
  };
  auto parse = [&](int col, auto& out) {
    const std::string_view s = field(col);
    const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
    return !s.empty() && r.ec == std::errc() && r.ptr == s.data() + s.size();
  };
  for (const IndexColumn& c : kIndexColumns) {
    const int col = m.at[fieldIndex(c.field)];
    const std::vector<int>& cols = m.perCamera[fieldIndex(c.field)];
    switch (c.field) {
      case IndexField::kSeq:
        if (!parse(col, row.seq)) return bad(col);
        break;
      case IndexField::kTimestamp:
        for (int k : cols) {
          std::int64_t t = 0;
          if (!parse(k, t)) return bad(k);
          row.timestampsNs.push_back(t);
        }
        break;
      case IndexField::kDisparityPx:
        if (!parse(col, row.disparityPx)) return bad(col);
        break;
      case IndexField::kDisparitySource:
        row.disparitySource = std::string(field(col));
        break;
      case IndexField::kAlignMs:
        if (!parse(col, row.alignMs)) return bad(col);
        break;
      case IndexField::kSsim:
        if (col >= 0 && !field(col).empty()) {
          double v = 0.0;
          if (!parse(col, v)) return bad(col);
          row.ssim = v;
        }
        break;
      case IndexField::kSsimScale:
        if (col >= 0 && !field(col).empty()) {
          int v = 0;
          if (!parse(col, v)) return bad(col);
          row.ssimScale = v;
        }
        break;
      case IndexField::kQualityFlag:
        if (col >= 0) {
          const std::string_view flag = field(col);
          if (!flag.empty() && flag != "low") {
            return Status::error(at + ": field 'quality_flag' value '" + std::string(flag) +
                                 "' is not '' or 'low'");
          }
          row.lowQuality = flag == "low";
        }
        break;
      case IndexField::kFile:
        for (int k : cols) row.files.emplace_back(field(k));
        break;
      case IndexField::kDisparityExact:
        if (col >= 0) {
          double v = 0.0;
          if (!parse(col, v)) return bad(col);
          row.disparityExact = v;
        }
        break;
      case IndexField::kDisparityBaseExact:
      case IndexField::kDisparityOffsetExact:
        if (col >= 0) {
          double v = 0.0;
          if (!parse(col, v)) return bad(col);
          (c.field == IndexField::kDisparityBaseExact ? row.disparityBaseExact
                                                      : row.disparityOffsetExact) = v;
        }
        break;
      case IndexField::kRawFile:
        for (int k : cols) {
          if (field(k).empty()) {
            return Status::error(at + ": field '" +
                                 std::string(header[static_cast<std::size_t>(k)]) + "' is empty");
          }
          row.rawFiles.emplace_back(field(k));
        }
        break;
      case IndexField::kLatDeg:
      case IndexField::kLonDeg:
      case IndexField::kAltMslM:
      case IndexField::kAltAglM:
      case IndexField::kRollDeg:
      case IndexField::kPitchDeg:
      case IndexField::kYawDeg:
      case IndexField::kTelemetryAgeMs:
        if (col >= 0 && !field(col).empty()) {
          double v = 0.0;
          if (!parse(col, v)) return bad(col);
          SetPose& pose = row.pose;
          double* const out[] = {&pose.latDeg,  &pose.lonDeg,        &pose.altMslM,
                                 &pose.altAglM, &pose.rollDeg,       &pose.pitchDeg,
                                 &pose.yawDeg,  &pose.telemetryAgeMs};
          *out[fieldIndex(c.field) - fieldIndex(IndexField::kLatDeg)] = v;
        }
        break;
    }
  }
  return Status::ok();
}

}  // namespace

Result<std::vector<IndexRow>> readIndex(const std::filesystem::path& indexCsv) {
  std::ifstream in(indexCsv, std::ios::binary);
  if (!in) {
    const int err = errno;
    return Status::error("index '" + indexCsv.string() + "': cannot open: " + errnoText(err));
  }
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  std::vector<std::string_view> lines;
  bool lastComplete = true;
  for (std::size_t from = 0; from < text.size();) {
    const std::size_t nl = text.find('\n', from);
    if (nl == std::string::npos) {
      lines.emplace_back(text.data() + from, text.size() - from);
      lastComplete = false;
      break;
    }
    lines.emplace_back(text.data() + from, nl - from);
    from = nl + 1;
  }
  const std::string where = "index '" + indexCsv.string() + "'";
  if (lines.empty() || (lines.size() == 1 && !lastComplete)) {
    return Status::error(where + ": no header line");
  }
  const auto header = splitFields(lines[0]);
  auto columns = mapColumns(header, where);
  if (!columns) return columns.status();
  std::vector<IndexRow> rows;
  for (std::size_t li = 1; li < lines.size(); ++li) {
    const bool isLast = li + 1 == lines.size();
    if (isLast && !lastComplete) break;  // torn by a crash mid-append
    if (lines[li].empty() || lines[li] == "\r") continue;
    const auto f = splitFields(lines[li]);
    const std::string at = where + " line " + std::to_string(li + 1);
    if (f.size() < header.size() && isLast) break;
    if (f.size() != header.size()) {
      return Status::error(at + ": " + std::to_string(f.size()) + " fields, the header has " +
                           std::to_string(header.size()));
    }
    IndexRow row;
    if (Status s = parseRow(columns.value(), header, f, at, row); !s) return s;
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace alignd
