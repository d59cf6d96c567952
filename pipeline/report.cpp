#include "pipeline/report.hpp"

#include <filesystem>

#include <fmt/format.h>

#include "core/io_detail.hpp"
#include "core/picture.hpp"

namespace scanpipe {

namespace {
// At most `n` points, evenly chosen: pictures of a million-point merge need no more.
PointCloud thinned(const PointCloud& c, std::size_t n) {
  if (c.size() <= n) return c;
  std::vector<std::uint32_t> keep;
  const double step = static_cast<double>(c.size()) / static_cast<double>(n);
  for (std::size_t k = 0; k < n; ++k) keep.push_back(static_cast<std::uint32_t>(static_cast<double>(k) * step));
  return select(c, keep);
}

std::string name_of(const std::string& path) { return std::filesystem::path(path).filename().string(); }

std::string escape(const std::string& s) {
  std::string out;
  for (const char ch : s) {
    if (ch == '<') out += "&lt;";
    else if (ch == '>') out += "&gt;";
    else if (ch == '&') out += "&amp;";
    else if (ch == '"') out += "&quot;";
    else out += ch;
  }
  return out;
}

std::string number(const nlohmann::json& v) {
  if (v.is_number_float()) return fmt::format("{:.4g}", v.get<double>());
  if (v.is_string()) return escape(v.get<std::string>());
  return escape(v.dump());
}

// A table of the array's objects, one column per key of the first.
std::string table(const nlohmann::json& rows, const std::vector<std::string>& keys) {
  std::string h = "<table><tr>";
  for (const auto& k : keys) h += "<th>" + escape(k) + "</th>";
  h += "</tr>\n";
  for (const auto& r : rows) {
    h += "<tr>";
    for (const auto& k : keys) h += "<td>" + (r.contains(k) ? number(r[k]) : "") + "</td>";
    h += "</tr>\n";
  }
  return h + "</table>\n";
}
}  // namespace

nlohmann::json write_scan_pictures(const ScanResult& r, const ScanPictures& p) {
  const PointCloud merged = thinned(r.merge.merged, 400000);
  // One camera for all three, chosen on the merge: the pictures line up.
  PictureOptions o;
  o.color = PictureColor::shade;
  write_picture(p.part, r.merge.reduced, o);
  o.color = PictureColor::view;
  write_picture(p.views, merged, o);
  o.color = PictureColor::error;
  o.reference = &r.merge.reduced;
  const PictureInfo e = write_picture(p.error, merged, o);
  return {{"error_scale", e.error_scale}};
}

void write_scan_html(const std::string& path, const nlohmann::json& j, const ScanPictures& p, const nlohmann::json& pj) {
  std::string h = "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>scanpipe scan report</title>\n<style>"
                  "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:1.5em}"
                  "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}figure{display:inline-block;margin:0 1em 1em 0}"
                  "img{max-width:460px;border:1px solid #ddd}</style></head><body>\n";
  h += "<h1>Scan report</h1>\n";
  h += fmt::format("<p>{} views, {} frames; {} points merged ({} of low quality left out where better ones are near), {} kept; {:.2f} s in all, "
                   "{:.2f} s after the last frame.</p>\n", j["views"].size(), number(j["frames"]), number(j["merged_points"]),
                   number(j.value("low_quality_left_out", 0)), number(j["kept"]), j["seconds"]["total"].get<double>(),
                   j["seconds"]["after_last_frame"].get<double>());
  h += fmt::format("<figure><img src=\"{}\" alt=\"the simplified cloud\"><figcaption>The simplified cloud ({} points), shaded.</figcaption></figure>\n",
                   escape(name_of(p.part)), number(j["kept"]));
  h += fmt::format("<figure><img src=\"{}\" alt=\"the merged views\"><figcaption>The merged views, one colour per view.</figcaption></figure>\n",
                   escape(name_of(p.views)));
  h += fmt::format("<figure><img src=\"{}\" alt=\"the simplification error\"><figcaption>Each merged point's distance to the nearest kept point's tangent plane: "
                   "blue none, red {} or more (the paper's Fig. 18).</figcaption></figure>\n",
                   escape(name_of(p.error)), number(pj["error_scale"]));
  if (j.contains("accuracy")) {
    nlohmann::json rows = nlohmann::json::array();
    for (const auto& [key, label] : {std::pair{"accuracy", "final"}, std::pair{"unfused_accuracy", "final, before the kept points' fusion"},
                                     std::pair{"best_single_view_accuracy", "best single view"}}) {
      if (!j.contains(key)) continue;
      nlohmann::json row = j[key];
      row["cloud"] = label;
      rows.push_back(row);
    }
    h += "<h2>Accuracy against the true part</h2>\n" + table(rows, {"cloud", "mean", "rms", "max", "mean_of_diagonal", "points"});
  }
  h += "<h2>Time (seconds)</h2>\n" + table(nlohmann::json::array({j["seconds"]}), {"total", "capture", "after_last_frame", "last_view", "register", "merge_and_simplify"});
  h += "<p>Of the merge and simplification:</p>\n" + table(nlohmann::json::array({j["seconds"]["merge"]}), {"transform", "low_quality", "simplify", "fuse"});
  h += "<h2>Views</h2>\n" + table(j["views"], {"view", "frames", "points", "capture_seconds", "decode_seconds", "triangulate_seconds", "normals_seconds",
                                               "normal_window", "denoise_seconds", "ready_after_last_frame"});
  h += "<h2>Registration pairs</h2>\n" + table(j["registration"]["pairs"], {"source", "target", "accepted", "why", "overlap", "rms", "final_rms", "correction_deg"});
  h += "<h2>Simplification (the paper's Table 1)</h2>\n" +
       table(nlohmann::json::array({j["simplification"]}), {"input_points", "initial_centroids", "boundary_clusters", "boundary_splits", "clusters", "leaves",
                                                            "refined_clusters", "kept", "max_depth"});
  h += "<h2>Parameters</h2>\n" + table(nlohmann::json::array({j["parameters"]}), {"normal_window", "denoise", "normal_tolerance", "ratio", "target", "space_interval"});
  h += "</body></html>\n";
  detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, h.data(), h.size(), path); });
}

}  // namespace scanpipe
