// locus._locus: the module definition and the argument conversions every binding uses.
#include <filesystem>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <fmt/format.h>
#include <pybind11/stl.h>

#include "common/config.h"
#include "common/rng.h"
#include "deploy/python/bindings.h"
#include "env/types.h"

namespace locus::python {

void ThrowIfError(const Status& status) {
  if (!status.ok()) throw py::value_error(status.message());
}

config::LocusConfig LoadConfigArg(const std::string& path_or_text) {
  std::error_code ec;
  if (path_or_text.find('\n') == std::string::npos && path_or_text.size() < 4096 &&
      std::filesystem::is_regular_file(path_or_text, ec))
    return ValueOrThrow(LoadConfigFile(path_or_text));
  config::LocusConfig config = ValueOrThrow(ParseConfigText(path_or_text, "<config text>"));
  ThrowIfError(ValidateConfig(config));
  return config;
}

namespace {

std::string ShapeText(const py::array& a) {
  std::string out = "[";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) out += (i ? ", " : "") + std::to_string(a.shape(i));
  return out + "]";
}

std::string ShapeText(std::initializer_list<py::ssize_t> shape) {
  std::string out = "[";
  bool first = true;
  for (py::ssize_t d : shape) {
    out += (first ? "" : ", ") + (d < 0 ? std::string("any") : std::to_string(d));
    first = false;
  }
  return out + "]";
}

void CheckShape(const py::array& a, const char* what, std::initializer_list<py::ssize_t> shape) {
  bool same = a.ndim() == static_cast<py::ssize_t>(shape.size());
  py::ssize_t i = 0;
  for (py::ssize_t d : shape) {
    if (!same) break;
    same = d < 0 || a.shape(i) == d;
    ++i;
  }
  if (!same)
    throw py::value_error(
        fmt::format("{}: shape {}, expected {}", what, ShapeText(a), ShapeText(shape)));
}

// numpy's one-letter dtype kind ('i', 'u', 'f', 'b', 'O', ...), read through Python (dtype::kind()
// inlines a pointer read that GCC 12 flags with -Wnull-dereference).
char DtypeKind(const py::array& a) { return a.dtype().attr("kind").cast<std::string>().at(0); }

py::array AsArray(const py::handle& h, const char* what) {
  if (!py::isinstance<py::array>(h) && !py::isinstance<py::sequence>(h))
    throw py::value_error(fmt::format("{}: expected a numpy array", what));
  return py::array::ensure(h);
}

}  // namespace

namespace {

// `array` as a C-contiguous array of T: its dtype kind must be one of `kinds` (numpy's letters),
// else ValueError "WHAT: dtype D is not EXPECTED"; its shape `shape`; converted if need be.
template <typename T>
py::array_t<T, py::array::c_style> Checked(const py::handle& array, const char* what,
                                           std::initializer_list<py::ssize_t> shape,
                                           std::string_view kinds, const char* expected) {
  py::array a = AsArray(array, what);
  if (!a) throw py::value_error(fmt::format("{}: not convertible to an array", what));
  if (kinds.find(DtypeKind(a)) == std::string_view::npos)
    throw py::value_error(
        fmt::format("{}: dtype {} is not {}", what, std::string(py::str(a.dtype())), expected));
  CheckShape(a, what, shape);
  return py::array_t<T, py::array::c_style | py::array::forcecast>::ensure(a);
}

}  // namespace

py::array_t<int32_t, py::array::c_style> IntArray(const py::handle& array, const char* what,
                                                  std::initializer_list<py::ssize_t> shape) {
  return Checked<int32_t>(array, what, shape, "iu", "an integer type");
}

py::array_t<float, py::array::c_style> FloatArray(const py::handle& array, const char* what,
                                                  std::initializer_list<py::ssize_t> shape) {
  return Checked<float>(array, what, shape, "fiub", "a number type");
}

py::array_t<uint8_t, py::array::c_style> MaskArray(const py::handle& array, const char* what,
                                                   std::initializer_list<py::ssize_t> shape) {
  return Checked<uint8_t>(array, what, shape, "biu", "bool or an integer type");
}

}  // namespace locus::python

PYBIND11_MODULE(_locus, m) {
  namespace py = pybind11;
  m.doc() = "locus: the radiation source localization environment and its trained policies";
  m.attr("NUM_ACTIONS") = locus::env::kNumActions;
  m.attr("ACTION_IDLE") = locus::env::kActionIdle;
  m.attr("ACTION_FLAG_NO_TARGET") = locus::env::kActionFlagNoTarget;
  m.attr("ACTION_FLAG_UNREACHABLE") = locus::env::kActionFlagUnreachable;
  m.attr("SCENARIOS") = py::make_tuple("reachable", "unreachable", "absent");
  m.def(
      "derive_seed",
      [](uint64_t seed, const std::vector<uint64_t>& ids) { return locus::DeriveSeed(seed, ids); },
      py::arg("seed"), py::arg("ids"),
      "The seed of stream `ids` under `seed` (C++ DeriveSeed): episode i of `locus-eval --seed S` "
      "is derive_seed(S, [i]).");
  m.def(
      "config_text",
      [](const std::string& path_or_text) {
        return locus::ConfigToText(locus::python::LoadConfigArg(path_or_text));
      },
      py::arg("config"), "The validated config (a path or text) as text format, every field set.");
  locus::python::BindEnv(m);
  locus::python::BindPolicy(m);
}
