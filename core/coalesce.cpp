#include "coalesce.hpp"

#include <algorithm>

namespace deformd {
namespace {

bool absolute_moves_of_same_points(const MoveCommand& a, const MoveCommand& b) {
  if (a.points.empty() || a.points.size() != b.points.size()) return false;
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    if (a.points[i].relative || b.points[i].relative || a.points[i].id != b.points[i].id) {
      return false;
    }
  }
  return true;
}

}  // namespace

bool supersedes(const Command& later, const Command& earlier) {
  if (!later.gesture || !earlier.gesture || *later.gesture != *earlier.gesture) return false;
  if (const auto* b = std::get_if<MoveCommand>(&later.body)) {
    const auto* a = std::get_if<MoveCommand>(&earlier.body);
    return a && absolute_moves_of_same_points(*a, *b);
  }
  if (const auto* b = std::get_if<TwistCommand>(&later.body)) {
    const auto* a = std::get_if<TwistCommand>(&earlier.body);
    return a && same_twist_axis(a->axis, b->axis) && a->options.region == b->options.region;
  }
  return false;
}

}  // namespace deformd
