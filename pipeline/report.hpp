#pragma once
// A scan's report for people: pictures of the result (core/picture.hpp) and one HTML page
// that shows them beside the report's tables. The JSON report (scan_report) stays the
// machine-readable record; the page is made from it.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pipeline/scan.hpp"

namespace scanpipe {

// Where each picture goes (the command stages them with the cloud).
struct ScanPictures {
  std::string part;   // the simplified cloud, shaded
  std::string views;  // the merged cloud, one colour per view
  std::string error;  // the merged cloud coloured by each point's distance to the nearest kept point's tangent plane (the paper's Fig. 18)
};

// Draws the three pictures; returns the figures the captions need (error scale).
nlohmann::json write_scan_pictures(const ScanResult& result, const ScanPictures& pictures);

// The HTML page: the summary, the pictures (referenced by file name, beside the page),
// the views, the registration pairs, the simplification's Table 1 counts and the accuracy.
// `pictures_json` is write_scan_pictures' answer.
void write_scan_html(const std::string& path, const nlohmann::json& report, const ScanPictures& pictures, const nlohmann::json& pictures_json);

}  // namespace scanpipe
