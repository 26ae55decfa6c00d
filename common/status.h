// Status and StatusOr: recoverable errors at I/O, config, parsing and transport boundaries.
//
// A Status is either OK or carries a code and a message that names what is wrong
// ("env.num_agents = 0 is out of range [1, 64]"). Both types are [[nodiscard]] so an error
// cannot be dropped silently. Broken invariants (bugs) use LOCUS_CHECK instead.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>
#include <utility>

namespace locus {

enum class StatusCode : int {
  kOk = 0,
  kInvalidArgument,  // bad config value, CLI argument or input sample
  kNotFound,         // a file or entity that should exist does not
  kDataLoss,         // a truncated or corrupt file
  kFailedPrecondition,
  kInternal,
  kUnavailable,  // transport or peer not reachable (yet)
};

class [[nodiscard]] Status {
 public:
  Status() = default;  // OK
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return Status(); }
  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: <message>", or "OK".
  std::string ToString() const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status InvalidArgument(std::string m) {
  return {StatusCode::kInvalidArgument, std::move(m)};
}
inline Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status DataLoss(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }
inline Status FailedPrecondition(std::string m) {
  return {StatusCode::kFailedPrecondition, std::move(m)};
}
inline Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }

// StatusOr<T>: a value or the Status explaining why there is none.
template <typename T>
class [[nodiscard]] StatusOr {
 public:
  StatusOr(T value) : value_(std::move(value)) {}         // NOLINT: implicit by design
  StatusOr(Status status) : status_(std::move(status)) {  // NOLINT: implicit by design
    if (status_.ok()) status_ = Internal("StatusOr constructed from an OK status without a value");
  }
  bool ok() const { return status_.ok(); }
  const Status& status() const { return status_; }
  // Precondition: ok(). Checked: calling value() on an error aborts with the error message.
  T& value() & {
    EnsureOk();
    return *value_;
  }
  const T& value() const& {
    EnsureOk();
    return *value_;
  }
  T&& value() && {
    EnsureOk();
    return std::move(*value_);
  }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  void EnsureOk() const {
    if (!status_.ok()) {
      std::fprintf(stderr, "StatusOr::value() on error: %s\n", status_.ToString().c_str());
      std::abort();
    }
  }
  Status status_;
  std::optional<T> value_;
};

}  // namespace locus

// Propagates a non-OK Status to the caller.
#define LOCUS_RETURN_IF_ERROR(expr)                \
  do {                                             \
    ::locus::Status locus_status_ = (expr);        \
    if (!locus_status_.ok()) return locus_status_; \
  } while (false)
