// The flat-foot impact of the swing sole and the leg swap in one call (`_stepper.Impact`, used by
// `impact.native_impact` through `native.flat_impact`, and on the toe by `impact.native_toe_impact`
// through `native.toe_impact`), in its own translation unit
// (`_stepper_impact.cpp`); `_stepper.cpp`'s module init binds it.
#pragma once

#include <pybind11/pybind11.h>

namespace zmp_stepper {

// Adds the class `Impact` to the extension module (after `Model`, whose copies it takes).
void bind_impact(pybind11::module_ & m);

}  // namespace zmp_stepper
