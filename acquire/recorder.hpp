#pragma once
// Recording as frames arrive: each frame is written by a writer thread of its own (the
// capture goes on meanwhile, up to a bounded number of frames in flight); a view is
// complete on disk before the next begins, and the manifest is rewritten atomically after
// each view, marked incomplete until finish(). A recording stopped at any point (Ctrl-C, a
// camera fault) is recognizably incomplete and readable up to its last complete view.
#include <memory>
#include <string>
#include <thread>

#include "core/acquisition.hpp"
#include "core/bounded_queue.hpp"
#include "core/recording.hpp"

namespace scanpipe {

class Recorder {
 public:
  // `dir` must not exist or be empty: it is written in place, not staged, so that an
  // interrupted recording is kept. `base` gives the calibration and pattern set.
  Recorder(const std::string& dir, Manifest base, FrameFormat format, int bit_depth);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  void add(Frame&& frame);  // queues the frame for writing (blocks while 8 are in flight)
  // Waits until the view's frames are on disk, then lists it in the manifest.
  void view_done(std::size_t view, int id, double turntable_deg, const Eigen::Matrix4d& pose);
  void finish(const nlohmann::json& capture);  // the manifest, complete
  const Manifest& manifest() const { return manifest_; }
  double write_seconds() const { return write_seconds_; }  // time the writer spent writing
  std::size_t bytes_written() const { return bytes_; }

 private:
  void write_loop();
  void drain();

  std::string dir_;
  Manifest manifest_;
  FrameFormat format_;
  struct Job {
    std::string file;  // where the frame goes
    Frame frame;
  };
  BoundedQueue<Job> queue_{8};
  std::thread writer_;
  std::mutex m_;
  std::condition_variable done_;
  std::size_t queued_ = 0, written_ = 0;
  std::string error_;
  std::vector<std::string> pattern_names_;  // frame_name() of each pattern, computed once
  std::vector<RecordedFrame> pending_;  // the current view's frames, in pattern order
  double write_seconds_ = 0;
  std::size_t bytes_ = 0;
};

}  // namespace scanpipe
