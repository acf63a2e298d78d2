// HTTP request ids (PROTOCOL.md 3): the `X-Request-Id` a caller sends, when it is an id a log
// can carry safely, or a new one. Echoed on the answer and written in the request's log line.
#pragma once

#include <string>
#include <string_view>

namespace deformd::server {

/// Whether `id` is taken as sent: 1 to 128 visible ASCII characters (0x21-0x7E), so that it
/// cannot break a log line or a header.
bool acceptable_request_id(std::string_view id);

/// `sent` when acceptable, else a new id: 16 lower-case hex digits from a per-thread generator
/// seeded by std::random_device (unique enough to find a request in the logs, not a secret).
std::string request_id_for(std::string_view sent);

}  // namespace deformd::server
