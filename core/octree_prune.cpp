#include "octree_prune.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <queue>
#include <stdexcept>
#include <tuple>
#include <utility>

namespace deformd {
namespace {

using Vec = std::array<double, 3>;

/// Items between two progress reports (~1-5 ms).
constexpr std::size_t report_chunk = 65536;

struct Coded {
  std::uint64_t code;
  std::uint32_t index;
};

/// Spreads the low 21 bits of v so that bit k lands at bit 3k.
std::uint64_t spread_bits(std::uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}

/// Stable LSD radix sort by code, 16 bits a pass; passes where every code has the same digit
/// are skipped.
void radix_sort(std::vector<Coded>& items, int bits, const detail::Progress& progress) {
  std::vector<Coded> buffer(items.size());
  std::vector<std::size_t> counts(1 << 16);
  for (int shift = 0; shift < bits; shift += 16) {
    const detail::Progress pass =
        progress.part(static_cast<double>(shift) / bits, std::min(1.0, (shift + 16.0) / bits));
    const detail::Progress counting = pass.part(0, 0.3), moving = pass.part(0.3, 1);
    std::fill(counts.begin(), counts.end(), 0);
    for (std::size_t k = 0; k < items.size(); ++k) {
      ++counts[(items[k].code >> shift) & 0xffff];
      if (k % report_chunk == 0) counting.report(k, items.size());
    }
    if (counts[(items.front().code >> shift) & 0xffff] == items.size()) continue;
    std::size_t sum = 0;
    for (std::size_t& c : counts) sum += std::exchange(c, sum);
    for (std::size_t k = 0; k < items.size(); ++k) {
      buffer[counts[(items[k].code >> shift) & 0xffff]++] = items[k];
      if (k % report_chunk == 0) moving.report(k, items.size());
    }
    items.swap(buffer);
  }
}

double distance_squared(const Vec& a, const Vec& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return dx * dx + dy * dy + dz * dz;
}

/// The pair a group merges next and its squared distance.
struct Pair {
  double distance_squared;
  std::size_t first, second;
};

Pair next_pair(const std::vector<Vec>& group) {
  const std::size_t k = group.size();
  if (k > 8) return {distance_squared(group[k - 2], group[k - 1]), k - 2, k - 1};
  Pair best{std::numeric_limits<double>::infinity(), 0, 1};
  for (std::size_t i = 0; i < k; ++i) {
    for (std::size_t j = i + 1; j < k; ++j) {
      const double d = distance_squared(group[i], group[j]);
      if (d < best.distance_squared) best = {d, i, j};
    }
  }
  return best;
}

/// The bounding box of `points` (3*n doubles): lo and hi corners.
struct Bounds {
  Vec lo, hi;
};

/// The bounding box of the n = points.size() / 3 points; throws std::invalid_argument at the
/// first non-finite coordinate.
Bounds checked_bounds(const std::vector<double>& points, const detail::Progress& progress) {
  const std::size_t n = points.size() / 3;
  Vec lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
         std::numeric_limits<double>::infinity()};
  Vec hi{-lo[0], -lo[1], -lo[2]};
  for (std::size_t i = 0; i < 3 * n; ++i) {
    if (!std::isfinite(points[i])) {
      throw std::invalid_argument("prune_points_octree: non-finite coordinate");
    }
    lo[i % 3] = std::min(lo[i % 3], points[i]);
    hi[i % 3] = std::max(hi[i % 3], points[i]);
    if (i % report_chunk == 0) progress.report(i, 3 * n);
  }
  return {lo, hi};
}

/// Morton codes of the points at `depth` in the bounding cube of `bounds` (its largest side),
/// each with its point's index, in input order.
std::vector<Coded> morton_codes(const std::vector<double>& points, const Bounds& bounds, int depth,
                                const detail::Progress& progress) {
  const std::size_t n = points.size() / 3;
  const Vec& lo = bounds.lo;
  const Vec& hi = bounds.hi;
  const double side = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
  const double cells_per_side = static_cast<double>(std::uint64_t{1} << depth);
  const double scale = side > 0 ? cells_per_side / side : 0.0;
  std::vector<Coded> coded(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint64_t code = 0;
    for (int k = 0; k < 3; ++k) {
      const double cell =
          std::min(std::floor((points[3 * i + k] - lo[k]) * scale), cells_per_side - 1);
      code |= spread_bits(static_cast<std::uint64_t>(cell)) << k;
    }
    coded[i] = {code, static_cast<std::uint32_t>(i)};
    if (i % report_chunk == 0) progress.report(i, n);
  }
  return coded;
}

/// first_split[L] for the sorted codes: how many consecutive pairs are first in different
/// cells at level L, 0..depth + 1 (level depth + 1 separates equal codes).
std::vector<std::size_t> first_splits(const std::vector<Coded>& coded, int depth,
                                      const detail::Progress& progress) {
  const std::size_t n = coded.size();
  std::vector<std::size_t> first_split(depth + 2, 0);
  for (std::size_t k = 1; k < n; ++k) {
    const std::uint64_t diff = coded[k].code ^ coded[k - 1].code;
    const int level = diff == 0 ? depth + 1 : depth - (63 - std::countl_zero(diff)) / 3;
    ++first_split[level];
    if (k % report_chunk == 0) progress.report(k, n);
  }
  return first_split;
}

/// The coarsest level L whose non-empty cells, cells(L) = 1 + splits at levels <= L, number
/// at least `target` (>= 1, below the point count), and that count.
std::pair<int, std::size_t> coarsest_level(const std::vector<std::size_t>& first_split,
                                           std::size_t target) {
  int level = 0;
  std::size_t cells = 1;
  while (cells < target) cells += first_split[++level];
  return {level, cells};
}

/// The code's cell at `at_level` (the code itself past `depth`).
std::uint64_t cell_prefix(std::uint64_t code, int at_level, int depth) {
  return at_level > depth ? code : code >> (3 * (depth - at_level));
}

/// The centroids of the level-`level` cells of the sorted codes, in their order, grouped by
/// their level-(level - 1) parent cell. At level 0: one group holding the centroid of all.
std::vector<std::vector<Vec>> cell_centroids(const std::vector<double>& points,
                                             const std::vector<Coded>& coded, int level, int depth,
                                             const detail::Progress& progress) {
  const std::size_t n = coded.size();
  std::vector<std::vector<Vec>> groups;
  std::size_t begin = 0;
  while (begin < n) {
    std::size_t end = begin + 1;
    if (level <= depth) {
      while (end < n && cell_prefix(coded[end].code, level, depth) ==
                            cell_prefix(coded[begin].code, level, depth)) {
        ++end;
      }
    }
    Vec sum{0, 0, 0};
    for (std::size_t k = begin; k < end; ++k) {
      for (int c = 0; c < 3; ++c) sum[c] += points[3 * std::size_t{coded[k].index} + c];
    }
    const double count = static_cast<double>(end - begin);
    const Vec centroid{sum[0] / count, sum[1] / count, sum[2] / count};
    if (level == 0) return {{centroid}};
    if (begin == 0 || cell_prefix(coded[begin].code, level - 1, depth) !=
                          cell_prefix(coded[begin - 1].code, level - 1, depth)) {
      groups.emplace_back();
    }
    groups.back().push_back(centroid);
    if (end / report_chunk != begin / report_chunk) progress.report(end, n);
    begin = end;
  }
  return groups;
}

/// Replaces, `merges` times, the closest pair of points within one group by its midpoint
/// (ties: the lower group). Pre-condition: `merges` <= the points in the groups minus the
/// number of groups (every group keeps a point).
void merge_closest_pairs(std::vector<std::vector<Vec>>& groups, std::size_t merges,
                         const detail::Progress& progress) {
  using Entry = std::tuple<double, std::size_t>;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> heap;
  for (std::size_t g = 0; g < groups.size(); ++g) {
    if (groups[g].size() > 1) heap.emplace(next_pair(groups[g]).distance_squared, g);
  }
  const std::size_t total = merges;
  for (; merges > 0; --merges) {
    const std::size_t g = std::get<1>(heap.top());
    heap.pop();
    std::vector<Vec>& group = groups[g];
    const Pair pair = next_pair(group);
    Vec& kept = group[pair.first];
    const Vec& removed = group[pair.second];
    kept = {(kept[0] + removed[0]) / 2, (kept[1] + removed[1]) / 2, (kept[2] + removed[2]) / 2};
    group.erase(group.begin() + static_cast<std::ptrdiff_t>(pair.second));
    if (group.size() > 1) heap.emplace(next_pair(group).distance_squared, g);
    if (merges % report_chunk == 0) progress.report(total - merges, total);
  }
}

/// The groups' points, in order, as 3*count doubles (`count`: how many there are).
std::vector<double> concatenated(const std::vector<std::vector<Vec>>& groups, std::size_t count) {
  std::vector<double> result;
  result.reserve(3 * count);
  for (const std::vector<Vec>& group : groups) {
    for (const Vec& p : group) result.insert(result.end(), p.begin(), p.end());
  }
  return result;
}

}  // namespace

std::vector<double> prune_points_octree(std::vector<double> points, std::size_t target,
                                        const PruneOptions& options,
                                        const detail::Progress& progress) {
  if (options.max_depth < 1 || options.max_depth > 21) {
    throw std::invalid_argument("prune_points_octree: max_depth must be in 1..21");
  }
  const std::size_t n = points.size() / 3;
  // The shares of the fraction, by the time each step took on 1.5M points.
  const detail::Progress checking = progress.part(0, 0.1), coding = progress.part(0.1, 0.3),
                         sorting = progress.part(0.3, 0.7), splitting = progress.part(0.7, 0.75),
                         grouping = progress.part(0.75, 0.95), merging = progress.part(0.95, 1);
  const Bounds bounds = checked_bounds(points, checking);
  if (n <= target) return points;
  if (target == 0) return {};

  // Morton codes in the bounding cube, sorted (stable, so equal codes keep input order).
  const int depth = options.max_depth;
  std::vector<Coded> coded = morton_codes(points, bounds, depth, coding);
  radix_sort(coded, 3 * depth, sorting);
  const auto [level, cells] = coarsest_level(first_splits(coded, depth, splitting), target);

  // Level-L cells become their centroid; they are grouped by their level-(L-1) parent.
  std::vector<std::vector<Vec>> groups = cell_centroids(points, coded, level, depth, grouping);
  if (level == 0) return concatenated(groups, 1);
  // Closest pairs within a parent cell merge first; ties go to the lower group.
  merge_closest_pairs(groups, cells - target, merging);
  return concatenated(groups, target);
}

}  // namespace deformd
