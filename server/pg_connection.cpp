#include "server/pg_connection.hpp"

#include <charconv>

namespace deformd::server {
namespace {

/// How long a connection attempt may take (libpq's connect_timeout, seconds).
constexpr const char* connect_timeout = "5";

std::string message_of(PGconn* conn) {
  std::string text = conn ? PQerrorMessage(conn) : "out of memory";
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  return text;
}

}  // namespace

std::int64_t PgResult::integer(int row, int column) const {
  const std::string_view cell = get(row, column);
  std::int64_t value = 0;
  const auto [end, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), value);
  if (ec != std::errc() || end != cell.data() + cell.size()) {
    throw PgError("PostgreSQL: expected an integer, got \"" + std::string(cell) + "\"", "");
  }
  return value;
}

PgConnection::PgConnection(const std::string& url) : conn_(nullptr, &PQfinish) {
  // The URL's own settings come first; connect_timeout only when it names none
  // (PQconnectdbParams with expand_dbname: later keywords override the URL's).
  const bool has_timeout = url.find("connect_timeout") != std::string::npos;
  const char* keys[] = {"dbname", has_timeout ? nullptr : "connect_timeout", nullptr};
  const char* values[] = {url.c_str(), connect_timeout, nullptr};
  conn_.reset(PQconnectdbParams(keys, values, 1));
  if (!conn_ || PQstatus(conn_.get()) != CONNECTION_OK) {
    throw PgError("cannot connect to PostgreSQL: " + message_of(conn_.get()), "");
  }
  // Only deformd's own messages: NOTICEs (e.g. "relation already exists") are not printed.
  PQsetNoticeProcessor(conn_.get(), [](void*, const char*) {}, nullptr);
}

PgResult PgConnection::exec(const std::string& sql, const std::vector<PgParam>& params,
                            bool binary_result) {
  std::vector<const char*> values;
  std::vector<int> lengths, formats;
  for (const PgParam& p : params) {
    values.push_back(p.value ? p.value->data() : nullptr);
    lengths.push_back(p.value ? static_cast<int>(p.value->size()) : 0);
    formats.push_back(p.binary ? 1 : 0);
  }
  // Text parameters must end in a NUL: copy them (binary ones are passed with their length).
  std::vector<std::string> texts;
  texts.reserve(params.size());
  for (std::size_t i = 0; i < params.size(); ++i) {
    if (params[i].value && !params[i].binary) {
      texts.emplace_back(*params[i].value);
      values[i] = texts.back().c_str();
    }
  }
  return checked(PQexecParams(conn_.get(), sql.c_str(), static_cast<int>(params.size()), nullptr,
                              values.data(), lengths.data(), formats.data(),
                              binary_result ? 1 : 0));
}

void PgConnection::exec_script(const std::string& sql) {
  checked(PQexec(conn_.get(), sql.c_str()));
}

PgResult PgConnection::checked(PGresult* raw) {
  PgResult result(raw);
  const ExecStatusType status = raw ? PQresultStatus(raw) : PGRES_FATAL_ERROR;
  if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
    const char* state = raw ? PQresultErrorField(raw, PG_DIAG_SQLSTATE) : nullptr;
    std::string text = raw ? PQresultErrorMessage(raw) : "";
    if (text.empty()) text = message_of(conn_.get());
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
    throw PgError("PostgreSQL: " + text, state ? state : "");
  }
  return result;
}

PgTransaction::PgTransaction(PgConnection& connection) : connection_(connection) {
  connection_.exec("BEGIN");
}

PgTransaction::~PgTransaction() {
  if (done_ || connection_.broken()) return;
  try {
    connection_.exec("ROLLBACK");
  } catch (...) {
    // A failed rollback leaves the connection broken or idle; the pool sees which.
  }
}

void PgTransaction::commit() {
  connection_.exec("COMMIT");
  done_ = true;
}

PgPool::Lease PgPool::get() {
  {
    std::lock_guard lock(mutex_);
    if (!idle_.empty()) {
      auto connection = std::move(idle_.back());
      idle_.pop_back();
      return Lease(*this, std::move(connection));
    }
  }
  return Lease(*this, std::make_unique<PgConnection>(url_));
}

void PgPool::give_back(std::unique_ptr<PgConnection> connection) {
  if (!connection || connection->broken()) return;
  std::lock_guard lock(mutex_);
  idle_.push_back(std::move(connection));
}

}  // namespace deformd::server
