#include "load/ply_reader.hpp"

#include <array>
#include <bit>
#include <charconv>
#include <cstdint>
#include <optional>
#include <string>

namespace deformd::load {
namespace {

constexpr std::size_t max_header_bytes = 64 * 1024;

/// A property's value size in bytes for a PLY type name; nullopt for an unknown type.
std::optional<std::size_t> type_size(std::string_view type) {
  static constexpr std::array<std::pair<std::string_view, std::size_t>, 16> sizes{{
      {"char", 1},
      {"int8", 1},
      {"uchar", 1},
      {"uint8", 1},
      {"short", 2},
      {"int16", 2},
      {"ushort", 2},
      {"uint16", 2},
      {"int", 4},
      {"int32", 4},
      {"uint", 4},
      {"uint32", 4},
      {"float", 4},
      {"float32", 4},
      {"double", 8},
      {"float64", 8},
  }};
  for (const auto& [name, size] : sizes) {
    if (name == type) return size;
  }
  return std::nullopt;
}

bool is_integer_type(std::string_view type) {
  return type != "float" && type != "float32" && type != "double" && type != "float64";
}

constexpr const char* axis_names[3] = {"x", "y", "z"};

struct Property {
  std::string name;
  int axis = -1;         ///< 0, 1, 2 for a property named x, y, z
  std::size_t size = 0;  ///< scalar: the value's size; list: the items' size
  bool list = false;
  std::size_t count_size = 0;  ///< list: the size of its integer count
  bool count_signed = false;   ///< list: char, short or int count (negative: malformed)
  bool is_float32 = false;     ///< a scalar float
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> properties;
  bool has_lists() const {
    for (const Property& p : properties) {
      if (p.list) return true;
    }
    return false;
  }
  /// A record's size without its lists' items: its size when it has no lists.
  std::size_t least_record_size() const {
    std::size_t size = 0;
    for (const Property& p : properties) size += p.list ? p.count_size : p.size;
    return size;
  }
};

/// Splits a header line into blank-separated words.
std::vector<std::string_view> words_of(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    const std::size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (i > start) words.push_back(line.substr(start, i - start));
  }
  return words;
}

std::uint64_t read_unsigned_le(const unsigned char* at, std::size_t size) {
  std::uint64_t value = 0;
  for (std::size_t k = 0; k < size; ++k) value |= std::uint64_t{at[k]} << (8 * k);
  return value;
}

struct Header {
  std::vector<Element> elements;
  std::size_t body_offset = 0;
};

Header parse_header(std::string_view bytes) {
  Header header;
  std::size_t at = 0;
  std::size_t number = 0;
  bool format_seen = false;
  bool ended = false;
  const auto fail = [&](const std::string& why) {
    return PlyError("PLY header line " + std::to_string(number) + ": " + why);
  };
  while (!ended) {
    const std::size_t newline = bytes.find('\n', at);
    if (newline == std::string_view::npos || newline >= max_header_bytes) {
      throw PlyError(bytes.size() < max_header_bytes && newline == std::string_view::npos
                         ? "PLY header without end_header (truncated?)"
                         : "PLY header longer than 64 KiB or without end_header");
    }
    std::string_view line = bytes.substr(at, newline - at);
    at = newline + 1;
    ++number;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    for (const char c : line) {
      if (static_cast<unsigned char>(c) < 0x20 && c != '\t') throw fail("a control character");
      if (static_cast<unsigned char>(c) >= 0x7f) throw fail("a character that is not ASCII");
    }
    const std::vector<std::string_view> words = words_of(line);
    if (number == 1) {
      if (words.size() != 1 || words[0] != "ply") throw PlyError("not a PLY file (no 'ply' line)");
      continue;
    }
    if (words.empty()) throw fail("an empty line");
    const std::string_view keyword = words[0];
    if (keyword == "comment" || keyword == "obj_info") continue;
    if (keyword == "format") {
      if (format_seen) throw fail("a second format line");
      if (words.size() != 3 || words[2] != "1.0") throw fail("expected 'format TYPE 1.0'");
      if (words[1] != "binary_little_endian") {
        throw fail("format " + std::string(words[1]) + ": only binary_little_endian is read");
      }
      format_seen = true;
    } else if (keyword == "element") {
      if (words.size() != 3) throw fail("expected 'element NAME COUNT'");
      Element element;
      element.name = std::string(words[1]);
      const std::string_view count = words[2];
      const auto [end, ec] =
          std::from_chars(count.data(), count.data() + count.size(), element.count);
      if (ec != std::errc() || end != count.data() + count.size()) {
        throw fail("element count '" + std::string(count) + "' is not a whole number");
      }
      for (const Element& other : header.elements) {
        if (other.name == element.name) throw fail("element " + element.name + " twice");
      }
      header.elements.push_back(std::move(element));
    } else if (keyword == "property") {
      if (header.elements.empty()) throw fail("a property before any element");
      Property property;
      if (words.size() >= 2 && words[1] == "list") {
        if (words.size() != 5) throw fail("expected 'property list COUNT_TYPE TYPE NAME'");
        const auto count_size = type_size(words[2]);
        const auto item_size = type_size(words[3]);
        if (!count_size || !is_integer_type(words[2])) {
          throw fail("list count type '" + std::string(words[2]) + "' is not an integer type");
        }
        if (!item_size) throw fail("unknown type '" + std::string(words[3]) + "'");
        property.list = true;
        property.count_size = *count_size;
        property.count_signed = words[2] == "char" || words[2] == "int8" || words[2] == "short" ||
                                words[2] == "int16" || words[2] == "int" || words[2] == "int32";
        property.size = *item_size;
        property.name = std::string(words[4]);
      } else {
        if (words.size() != 3) throw fail("expected 'property TYPE NAME'");
        const auto size = type_size(words[1]);
        if (!size) throw fail("unknown type '" + std::string(words[1]) + "'");
        property.size = *size;
        property.is_float32 = words[1] == "float" || words[1] == "float32";
        property.name = std::string(words[2]);
      }
      for (int axis = 0; axis < 3; ++axis) {
        if (property.name == axis_names[axis]) property.axis = axis;
      }
      Element& element = header.elements.back();
      for (const Property& other : element.properties) {
        if (other.name == property.name) {
          throw fail("property " + property.name + " twice in element " + element.name);
        }
      }
      element.properties.push_back(std::move(property));
    } else if (keyword == "end_header") {
      if (words.size() != 1) throw fail("words after end_header");
      ended = true;
    } else {
      throw fail("unknown keyword '" + std::string(keyword) + "'");
    }
  }
  if (!format_seen) throw PlyError("PLY header without a format line");
  header.body_offset = at;
  return header;
}

/// Measures the record of `element` at `at` (`left` bytes from there on): its size with its
/// lists' items, and, when `xyz` is given, the offsets of its properties x, y, z. nullopt when
/// the record ends past the bytes left or a list has a negative count.
std::optional<std::size_t> measure_record(const Element& element, const unsigned char* at,
                                          std::size_t left, std::array<std::size_t, 3>* xyz) {
  std::size_t size = 0;
  for (const Property& p : element.properties) {
    if (xyz != nullptr && p.axis >= 0) (*xyz)[static_cast<std::size_t>(p.axis)] = size;
    if (!p.list) {
      if (p.size > left - size) return std::nullopt;
      size += p.size;
      continue;
    }
    if (p.count_size > left - size) return std::nullopt;
    const std::uint64_t raw = read_unsigned_le(at + size, p.count_size);
    if (p.count_signed && (raw >> (8 * p.count_size - 1)) != 0) return std::nullopt;
    size += p.count_size;
    if (raw > (left - size) / p.size) return std::nullopt;
    size += static_cast<std::size_t>(raw) * p.size;
  }
  return size;
}

float float_at(const unsigned char* at) {
  return std::bit_cast<float>(static_cast<std::uint32_t>(read_unsigned_le(at, 4)));
}

}  // namespace

PlyPositions read_ply_positions(std::string_view bytes) {
  const Header header = parse_header(bytes);
  const Element* vertex = nullptr;
  for (const Element& element : header.elements) {
    if (element.name == "vertex") vertex = &element;
  }
  if (vertex == nullptr) throw PlyError("PLY file without a vertex element");
  for (int axis = 0; axis < 3; ++axis) {
    const Property* found = nullptr;
    for (const Property& p : vertex->properties) {
      if (p.axis == axis) found = &p;
    }
    if (found == nullptr) {
      throw PlyError(std::string("PLY vertex element without property ") + axis_names[axis]);
    }
    if (found->list || !found->is_float32) {
      throw PlyError("PLY vertex property " + found->name + " is not a float (float32)");
    }
  }

  PlyPositions out;
  const std::string_view body = bytes.substr(header.body_offset);
  const auto* data = reinterpret_cast<const unsigned char*>(body.data());
  std::size_t at = 0;
  for (const Element& element : header.elements) {
    const std::string where = "PLY element " + element.name;
    const bool is_vertex = &element == vertex;
    const std::size_t left = body.size() - at;
    // Every record takes at least this much: the count bounds the loops and the allocation.
    const std::size_t least = element.least_record_size();
    if (least == 0) continue;  // no properties: its records take no bytes
    if (element.count > left / least) {
      throw PlyError(where + ": " + std::to_string(element.count) + " records of at least " +
                     std::to_string(least) + " bytes do not fit in the " + std::to_string(left) +
                     " bytes left (truncated?)");
    }
    const auto count = static_cast<std::size_t>(element.count);
    if (!is_vertex && !element.has_lists()) {
      at += count * least;
      continue;
    }
    if (is_vertex) out.positions.reserve(3 * count);
    for (std::size_t i = 0; i < count; ++i) {
      std::array<std::size_t, 3> xyz{};
      const auto size =
          measure_record(element, data + at, body.size() - at, is_vertex ? &xyz : nullptr);
      if (!size) {
        throw PlyError(where + ": record " + std::to_string(i) + " of " + std::to_string(count) +
                       " ends past the file's end (truncated?) or has a negative list count");
      }
      if (is_vertex) {
        for (std::size_t axis = 0; axis < 3; ++axis) {
          out.positions.push_back(float_at(data + at + xyz[axis]));
        }
      }
      at += *size;
    }
    if (is_vertex) out.vertex_count = count;
    if (element.name == "face") out.face_count = count;
  }
  if (at != body.size()) {
    throw PlyError("PLY file has " + std::to_string(body.size() - at) +
                   " bytes after its last element");
  }
  return out;
}

}  // namespace deformd::load
