#include "acquire/recorder.hpp"

#include <chrono>
#include <filesystem>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/stopwatch.hpp"

namespace scanpipe {

Recorder::Recorder(const std::string& dir, Manifest base, FrameFormat format, int bit_depth)
    : dir_(dir), manifest_(std::move(base)), format_(format) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(dir, ec) && !(fs::is_directory(dir, ec) && fs::is_empty(dir, ec)))
    throw Error(dir, "", "exists and is not an empty folder: a recording goes into a new or empty folder (nothing was overwritten)");
  fs::create_directories(dir, ec);
  if (ec) throw Error(dir, "", "cannot create the folder: " + ec.message());
  for (const PatternFrame& f : pattern_frames(manifest_.patterns)) pattern_names_.push_back(frame_name(f));
  manifest_.views.clear();
  manifest_.complete = false;
  manifest_.bit_depth = bit_depth;
  write_manifest(dir_, manifest_);  // a recording from the start, with no view yet
  writer_ = std::thread([this] { write_loop(); });
}

Recorder::~Recorder() {
  queue_.close();
  if (writer_.joinable()) writer_.join();
}

void Recorder::add(Frame&& f) {
  if (f.pattern >= pattern_names_.size()) throw Error(dir_, fmt::format("view {}", f.view), fmt::format("pattern {} is not in the pattern set", f.pattern));
  RecordedFrame r;
  r.file = fmt::format("view_{:03d}/frame_{:03d}{}", manifest_.views.size(), f.pattern, extension(format_));
  r.pattern = pattern_names_[f.pattern];
  r.timestamp = f.host_time;
  r.frame_id = f.frame_id;
  r.camera_timestamp_ns = f.camera_timestamp_ns;
  r.attempts = f.attempts;
  pending_.push_back(r);
  {
    std::lock_guard lock(m_);
    if (!error_.empty()) throw Error(dir_, "", error_);
    ++queued_;
  }
  queue_.push(Job{(std::filesystem::path(dir_) / r.file).string(), std::move(f)});
}

void Recorder::write_loop() {
  while (auto job = queue_.pop()) {
    const auto t0 = SteadyClock::now();
    const std::string& file = job->file;
    const Frame* f = &job->frame;
    std::string problem;
    std::uintmax_t size = 0;
    try {
      std::filesystem::create_directories(std::filesystem::path(file).parent_path());
      write_frame(file, f->pixels, f->width, f->height, manifest_.bit_depth);
      size = std::filesystem::file_size(file);
    } catch (const std::exception& e) {
      problem = e.what();
    }
    std::lock_guard lock(m_);
    bytes_ += size;
    write_seconds_ += seconds_since(t0);
    if (!problem.empty() && error_.empty()) error_ = problem;
    ++written_;
    done_.notify_all();
  }
}

void Recorder::drain() {
  std::unique_lock lock(m_);
  done_.wait(lock, [&] { return written_ == queued_; });
  if (!error_.empty()) throw Error(dir_, "", error_);
}

void Recorder::view_done(std::size_t view, int id, double turntable_deg, const Eigen::Matrix4d& pose) {
  drain();
  const std::size_t expected = pattern_names_.size();
  if (pending_.size() != expected)
    throw Error(dir_, fmt::format("view {}", view), fmt::format("{} frames of {} captured", pending_.size(), expected));
  RecordedView v;
  v.id = id;
  v.turntable_deg = turntable_deg;
  v.pose = pose;
  v.frames = std::move(pending_);
  pending_.clear();
  manifest_.views.push_back(std::move(v));
  write_manifest(dir_, manifest_);
}

void Recorder::finish(const nlohmann::json& capture) {
  drain();
  manifest_.capture = capture;
  manifest_.complete = true;
  write_manifest(dir_, manifest_);
}

}  // namespace scanpipe
