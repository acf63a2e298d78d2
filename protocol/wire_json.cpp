#include "protocol/wire_json.hpp"

#include <exception>
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

namespace deformd::protocol {
namespace {

using nlohmann::json;

/// Builds the value like nlohmann's DOM parser does, keeping the path to the value being read
/// so that an error can say where it is, and refusing deep nesting as it goes.
class WireJsonBuilder final : public nlohmann::json_sax<json> {
 public:
  explicit WireJsonBuilder(int max_depth) : max_depth_(max_depth) {}

  json& root() { return root_; }
  std::optional<Error>& error() { return error_; }

  bool null() override { return add(nullptr); }
  bool boolean(bool value) override { return add(value); }
  bool number_integer(number_integer_t value) override { return add(value); }
  bool number_unsigned(number_unsigned_t value) override { return add(value); }
  bool number_float(number_float_t value, const string_t&) override { return add(value); }
  bool string(string_t& value) override { return add(std::move(value)); }
  bool binary(binary_t& value) override { return add(json::binary(std::move(value))); }
  bool start_object(std::size_t) override { return open(json::object()); }
  bool key(string_t& value) override {
    levels_.back().key = std::move(value);
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t) override { return open(json::array()); }
  bool end_array() override { return close(); }

  bool parse_error(std::size_t, const std::string&,
                   const nlohmann::detail::exception& error) override {
    if (error.id == 406) {
      // out_of_range 406: a number that does not fit a double.
      error_ = make_error(error_code::bad_argument, path() + ": number out of range");
    } else {
      // what() is "[json.exception.parse_error.101] parse error at line 1, column 5: ...".
      // Its "last read: '...'" quotes the input, which may not be UTF-8: the message keeps
      // printable ASCII only ('?' for the rest), so a reply always dumps as valid JSON.
      const std::string_view what = error.what();
      const std::size_t tag_end = what.find("] ");
      std::string message(tag_end == std::string_view::npos ? what : what.substr(tag_end + 2));
      for (char& c : message) {
        if (c < 0x20 || c > 0x7e) c = '?';
      }
      error_ = make_error(error_code::bad_json, std::move(message));
    }
    return false;
  }

 private:
  struct Level {
    json* container = nullptr;
    std::string key;  ///< objects: the key of the value being read
  };

  /// Where the next value goes, as a path: "points[1].to[2]".
  std::string path() const {
    std::string out;
    for (std::size_t i = 0; i < levels_.size(); ++i) {
      const Level& level = levels_[i];
      if (level.container->is_array()) {
        // Below the innermost level the element being read is already in its array.
        const std::size_t size = level.container->size();
        out.push_back('[');
        out.append(std::to_string(i + 1 < levels_.size() ? size - 1 : size));
        out.push_back(']');
      } else {
        if (!out.empty()) out += '.';
        out += level.key;
      }
    }
    return out.empty() ? "(top level)" : out;
  }

  template <class Value>
  json* place(Value&& value) {
    if (levels_.empty()) {
      root_ = json(std::forward<Value>(value));
      return &root_;
    }
    Level& top = levels_.back();
    if (top.container->is_array()) {
      top.container->push_back(json(std::forward<Value>(value)));
      return &top.container->back();
    }
    json& slot = (*top.container)[top.key];
    slot = json(std::forward<Value>(value));
    return &slot;
  }

  template <class Value>
  bool add(Value&& value) {
    place(std::forward<Value>(value));
    return true;
  }

  bool open(json container) {
    if (static_cast<int>(levels_.size()) >= max_depth_) {
      error_ = make_error(error_code::bad_json,
                          "JSON nested deeper than " + std::to_string(max_depth_) + " levels");
      return false;
    }
    json* placed = place(std::move(container));
    levels_.push_back(Level{placed, {}});
    return true;
  }

  bool close() {
    levels_.pop_back();
    return true;
  }

  const int max_depth_;
  json root_;
  std::vector<Level> levels_;
  std::optional<Error> error_;
};

}  // namespace

Result<json> parse_wire_json(std::string_view text, const WireJsonLimits& limits) {
  try {
    if (text.size() > limits.max_bytes) {
      return make_error(error_code::too_large, "JSON text of " + std::to_string(text.size()) +
                                                   " bytes (at most " +
                                                   std::to_string(limits.max_bytes) + ")");
    }
    WireJsonBuilder builder(limits.max_depth);
    const bool ok = json::sax_parse(text, &builder);
    if (!ok || builder.error()) {
      if (builder.error()) return std::move(*builder.error());
      return make_error(error_code::bad_json, "not valid JSON");
    }
    return std::move(builder.root());
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& error) {
    return make_error(error_code::internal, std::string("reading JSON failed: ") + error.what());
  }
}

std::string shown(std::string_view text) {
  std::string out;
  for (char c : text.substr(0, 64)) out += (c >= 0x20 && c <= 0x7e) ? c : '?';
  if (text.size() > 64) out += "...";
  return out;
}

std::optional<Error> check_fields(const nlohmann::json& object, std::string_view path,
                                  std::initializer_list<std::string_view> allowed) {
  for (const auto& [key, value] : object.items()) {
    bool known = false;
    for (const std::string_view name : allowed) known = known || key == name;
    if (!known) {
      return make_error("bad_argument", (path.empty() ? std::string() : std::string(path) + ": ") +
                                            "unknown field \"" + shown(key) + "\"");
    }
  }
  return std::nullopt;
}

Result<json> read_request_id(const json& id, std::size_t max_bytes) {
  if (!(id.is_null() || id.is_boolean() || id.is_number() || id.is_string())) {
    return make_error("bad_argument", "id: expected a string, number, boolean or null");
  }
  if (id.dump(-1, ' ', false, json::error_handler_t::replace).size() > max_bytes) {
    return make_error("too_large",
                      "id: longer than " + std::to_string(max_bytes) + " bytes of JSON");
  }
  return id;
}

}  // namespace deformd::protocol
