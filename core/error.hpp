#pragma once
// The project's one error type: what failed and where (file, line/byte/key/frame).
#include <stdexcept>
#include <string>

namespace scanpipe {

class Error : public std::runtime_error {
 public:
  // file: the path concerned (may be empty); where: "line 12", "byte 4096",
  // "key simplify.interval", "property nx" ...; problem: what is wrong.
  Error(std::string file, std::string where, std::string problem);

  const std::string& file() const { return file_; }
  const std::string& where() const { return where_; }
  const std::string& problem() const { return problem_; }

 private:
  std::string file_, where_, problem_;
};

}  // namespace scanpipe
