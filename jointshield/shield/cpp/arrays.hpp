// NumPy arrays at the boundary of the extension (module.cpp, loop.cpp).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>

#include "dynamics.hpp"

namespace jointshield {

// A finite float64 vector of n entries laid out contiguously, or null (the Python side then
// converts it, or raises naming the problem).
inline const double* finite_vector(pybind11::handle h, pybind11::ssize_t n) {
  namespace py = pybind11;
  if (!py::isinstance<py::array_t<double>>(h)) return nullptr;
  auto arr = py::reinterpret_borrow<py::array>(h);
  if (arr.ndim() != 1 || arr.shape(0) != n || !arr.dtype().is(py::dtype::of<double>())) return nullptr;
  if (!(arr.flags() & py::array::c_style)) return nullptr;
  const double* p = static_cast<const double*>(arr.data());
  for (py::ssize_t i = 0; i < n; ++i) {
    if (!std::isfinite(p[i])) return nullptr;
  }
  return p;
}

// A new NumPy array holding x.
inline pybind11::array_t<double> array(const Vec& x) {
  pybind11::array_t<double> out(x.size());
  std::copy(x.data(), x.data() + x.size(), out.mutable_data());
  return out;
}

}  // namespace jointshield
