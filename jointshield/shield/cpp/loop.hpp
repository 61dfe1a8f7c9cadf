// The simulator's control loop, compiled (jointshield.simulation.simulate): loop.cpp.
#pragma once

#include <pybind11/pybind11.h>

namespace jointshield {

// Adds the class Loop to the extension's module.
void bind_loop(pybind11::module_& m);

}  // namespace jointshield
