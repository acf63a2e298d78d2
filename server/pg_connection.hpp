#pragma once
// A thin layer over libpq for the shared store (pg_store.hpp): a connection, parameterised
// statements, results, and a small pool. Every failure throws PgError (a StorageError) with
// PostgreSQL's message and SQLSTATE.

#include <libpq-fe.h>

#include <cstdint>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "server/storage.hpp"

namespace deformd::server {

/// A failed connection or statement; sqlstate is PostgreSQL's code ("23505": a unique key was
/// violated), empty when the connection itself failed.
class PgError : public StorageError {
 public:
  PgError(const std::string& what, std::string sqlstate)
      : StorageError(what), sqlstate_(std::move(sqlstate)) {}
  const std::string& sqlstate() const { return sqlstate_; }
  bool unique_violation() const { return sqlstate_ == "23505"; }

 private:
  std::string sqlstate_;
};

/// One statement parameter: text, or bytes sent in binary (bytea); nullopt is SQL NULL.
struct PgParam {
  std::optional<std::string_view> value;
  bool binary = false;
  static PgParam text(std::string_view v) { return {v, false}; }
  static PgParam bytes(std::string_view v) { return {v, true}; }
  static PgParam null() { return {std::nullopt, false}; }
};

/// A statement's rows. Cells are read as text (or as raw bytes for a binary result).
class PgResult {
 public:
  explicit PgResult(PGresult* result) : result_(result, &PQclear) {}
  int rows() const { return PQntuples(result_.get()); }
  bool is_null(int row, int column) const { return PQgetisnull(result_.get(), row, column) != 0; }
  std::string_view get(int row, int column) const {
    return {PQgetvalue(result_.get(), row, column),
            static_cast<std::size_t>(PQgetlength(result_.get(), row, column))};
  }
  std::string text(int row, int column) const { return std::string(get(row, column)); }
  /// Rows an INSERT, UPDATE or DELETE touched.
  std::uint64_t affected() const {
    const char* text = PQcmdTuples(result_.get());
    return text && *text ? std::strtoull(text, nullptr, 10) : 0;
  }
  /// A cell holding a decimal integer. Throws PgError when it is not one.
  std::int64_t integer(int row, int column) const;

 private:
  std::unique_ptr<PGresult, void (*)(PGresult*)> result_;
};

class PgConnection {
 public:
  /// Connects to `url` (a libpq connection string or URI; connect_timeout is added when it names
  /// none). Throws PgError.
  explicit PgConnection(const std::string& url);
  PgConnection(const PgConnection&) = delete;
  PgConnection& operator=(const PgConnection&) = delete;

  /// Runs one statement with $1.. parameters. binary_result: cells come back in PostgreSQL's
  /// binary form (bytea as its bytes). Throws PgError (the connection stays usable unless
  /// broken() says otherwise).
  PgResult exec(const std::string& sql, const std::vector<PgParam>& params = {},
                bool binary_result = false);
  /// Runs statements without parameters, separated by semicolons (a schema). Throws PgError.
  void exec_script(const std::string& sql);
  /// True when the connection was lost (a pool drops it).
  bool broken() const { return PQstatus(conn_.get()) != CONNECTION_OK; }
  /// This connection's server process id (pg_backend_pid()).
  int backend_pid() const { return PQbackendPID(conn_.get()); }

 private:
  /// `raw` as a result, or PgError when it reports a failure.
  PgResult checked(PGresult* raw);

  std::unique_ptr<PGconn, void (*)(PGconn*)> conn_;
};

/// BEGIN ... COMMIT on a connection: rolled back when left without commit().
class PgTransaction {
 public:
  explicit PgTransaction(PgConnection& connection);
  ~PgTransaction();
  PgTransaction(const PgTransaction&) = delete;
  PgTransaction& operator=(const PgTransaction&) = delete;
  void commit();

 private:
  PgConnection& connection_;
  bool done_ = false;
};

/// Connections to one database, made when needed and kept for reuse. Thread-safe.
class PgPool {
 public:
  explicit PgPool(std::string url) : url_(std::move(url)) {}

  /// A connection for the holder's use; back in the pool when it goes (dropped if broken).
  class Lease {
   public:
    Lease(PgPool& pool, std::unique_ptr<PgConnection> connection)
        : pool_(pool), connection_(std::move(connection)) {}
    ~Lease() { pool_.give_back(std::move(connection_)); }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    PgConnection& operator*() { return *connection_; }
    PgConnection* operator->() { return connection_.get(); }

   private:
    PgPool& pool_;
    std::unique_ptr<PgConnection> connection_;
  };

  /// Throws PgError when a new connection cannot be made.
  Lease get();
  const std::string& url() const { return url_; }

 private:
  void give_back(std::unique_ptr<PgConnection> connection);

  const std::string url_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<PgConnection>> idle_;
};

}  // namespace deformd::server
