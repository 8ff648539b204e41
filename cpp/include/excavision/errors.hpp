// Typed exceptions of excavision. Every bad input throws one of these with a message that says
// what was wrong; nothing prints to stderr and nothing returns a silent default.
#pragma once
#include <stdexcept>
#include <string>

namespace excavision {

/// Bad argument: wrong shape, NaN/inf, out of range, inconsistent sizes, degenerate geometry.
class InvalidInput : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

/// A file that cannot be read or is corrupt/inconsistent. The message names the file.
class FileFormatError : public std::runtime_error {
 public:
  FileFormatError(const std::string& path, const std::string& problem)
      : std::runtime_error(path + ": " + problem), path_(path) {}
  const std::string& path() const noexcept { return path_; }

 private:
  std::string path_;
};

/// Refusing to overwrite an existing file (writers never overwrite unless asked).
class FileExistsError : public std::runtime_error {
 public:
  explicit FileExistsError(const std::string& path)
      : std::runtime_error(path + ": exists; pass overwrite=true (--force) to replace it"),
        path_(path) {}
  const std::string& path() const noexcept { return path_; }

 private:
  std::string path_;
};

/// A computation that could not produce a defined result (e.g. a fit that did not converge)
/// on input that was itself valid.
class NumericalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace excavision
