#include "excavision/excavision.hpp"

namespace excavision {
const char* version() { return EXCAVISION_VERSION; }
}  // namespace excavision
