// Umbrella header of the excavision C++ API.
#pragma once
#include "excavision/body_of_revolution.hpp"
#include "excavision/camera.hpp"
#include "excavision/config.hpp"
#include "excavision/cylinder_fit.hpp"
#include "excavision/errors.hpp"
#include "excavision/identify.hpp"
#include "excavision/axis_paper.hpp"
#include "excavision/io.hpp"
#include "excavision/pose.hpp"
#include "excavision/render.hpp"
#include "excavision/rig.hpp"
#include "excavision/stereo.hpp"
#include "excavision/dynamic_watershed.hpp"
#include "excavision/errors.hpp"
#include "excavision/identify.hpp"
#include "excavision/axis_paper.hpp"
#include "excavision/io.hpp"
#include "excavision/pose.hpp"
#include "excavision/roi.hpp"
#include "excavision/seeds.hpp"
#include "excavision/segment.hpp"
#include "excavision/visible.hpp"
#include "excavision/types.hpp"
#include "excavision/watershed.hpp"

namespace excavision {
/// Library version, "MAJOR.MINOR.PATCH".
const char* version();
}  // namespace excavision
