// The Python module `locus._locus` (pybind11): what its binding files share.
//
// The module is a thin layer over the C++ libraries: env::VectorEnv and env::State for the
// environments (env_bindings.cc), nn::ModelBundle with the greedy or sampled decision rule of
// locus-eval for the policies (policy_bindings.cc). Every error the C++ side reports as a Status
// (a bad config, an illegal action, a model file that does not fit) is raised as ValueError with
// the same message; nothing aborts the interpreter on input that came from Python.
#pragma once

#include <cstdint>
#include <string>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "common/proto/config.pb.h"
#include "common/status.h"

namespace locus::python {

namespace py = pybind11;

// Raises ValueError(status.message()) unless `status` is OK.
void ThrowIfError(const Status& status);
template <typename T>
T ValueOrThrow(StatusOr<T> value) {
  ThrowIfError(value.status());
  return std::move(value).value();
}

// A config from a file path or from text-format text, validated (LoadConfigFile's and
// ValidateConfig's errors as ValueError). An argument that names an existing file is read from
// it; anything else is parsed as text.
config::LocusConfig LoadConfigArg(const std::string& path_or_text);

// A new C-contiguous numpy array of `shape` (the one copy an observation makes).
template <typename T>
py::array_t<T> NewArray(std::initializer_list<py::ssize_t> shape) {
  return py::array_t<T>(std::vector<py::ssize_t>(shape));
}

// `array` as a C-contiguous int32 array: integer dtypes are converted, anything else (floats,
// objects) is a ValueError naming `what`, as is a shape other than `shape`.
py::array_t<int32_t, py::array::c_style> IntArray(const py::handle& array, const char* what,
                                                  std::initializer_list<py::ssize_t> shape);
// `array` as a C-contiguous float32 array of `shape` (-1: any size), else ValueError naming
// `what` and the shapes.
py::array_t<float, py::array::c_style> FloatArray(const py::handle& array, const char* what,
                                                  std::initializer_list<py::ssize_t> shape);
// `array` as a C-contiguous uint8 array of `shape` (bool or integer dtype), else ValueError.
py::array_t<uint8_t, py::array::c_style> MaskArray(const py::handle& array, const char* what,
                                                   std::initializer_list<py::ssize_t> shape);

void BindEnv(py::module_& m);
void BindPolicy(py::module_& m);

}  // namespace locus::python
