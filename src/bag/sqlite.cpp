// rosbag2 sqlite3 storage (.db3). Tables: topics(id, name, type, serialization_format, ...) and
// messages(id, topic_id, timestamp, data); schema 1 (Foxy) had only those columns, 2 added
// offered_qos_profiles, 3 (Humble) the schema and metadata tables, 4 (Iron+) type_description_hash and
// message_definitions. Only the columns common to all are read, so 1-4 (and later ones that keep
// them) work. A split bag's files are merged by timestamp.
#include <sqlite3.h>

#include <algorithm>

#include "bag_internal.hpp"

namespace mepnav::bag::detail {
namespace {

class SqliteFile {
 public:
  explicit SqliteFile(const std::filesystem::path& path) : name_(path.string()) {
    if (sqlite3_open_v2(name_.c_str(), &db_, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK)
      fail("cannot open as sqlite3");
  }
  ~SqliteFile() {
    if (stmt_) sqlite3_finalize(stmt_);
    sqlite3_close(db_);
  }
  [[noreturn]] void fail(const std::string& what) const {
    throw Error({name_}, what + ": " + (db_ ? sqlite3_errmsg(db_) : "out of memory") +
                             " (a corrupt or truncated .db3 file?)");
  }
  sqlite3_stmt* prepare(const std::string& sql) {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr) != SQLITE_OK) fail("cannot query '" + sql + "'");
    return s;
  }
  int schema_version() {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db_, "SELECT schema_version FROM schema", -1, &s, nullptr) != SQLITE_OK) {
      sqlite3_finalize(s);
      return 0;  // before schema 3 there was no schema table
    }
    int v = 0;
    if (sqlite3_step(s) == SQLITE_ROW) v = sqlite3_column_int(s, 0);
    sqlite3_finalize(s);
    return v;
  }

  const std::string name_;
  sqlite3* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;  ///< the running message query
  bool has_row_ = false;
  std::int64_t row_ = 0;          ///< rows stepped so far (for error messages)
  std::vector<std::size_t> topic_map_;  ///< file topic id -> reader topic index (SIZE_MAX = unknown)
  std::int64_t count_ = 0;
};

class SqliteReader : public BagReader {
 public:
  explicit SqliteReader(const std::vector<std::filesystem::path>& paths) {
    for (const auto& p : paths) {
      files_.push_back(std::make_unique<SqliteFile>(p));
      names_.push_back(p.string());
      SqliteFile& f = *files_.back();
      f.schema_version();
      sqlite3_stmt* s = f.prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id");
      int rc;
      while ((rc = sqlite3_step(s)) == SQLITE_ROW) {
        const std::int64_t id = sqlite3_column_int64(s, 0);
        auto text = [&](int c) {
          const auto* t = sqlite3_column_text(s, c);
          return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
        };
        const std::string format = text(3);
        if (format != "cdr" && format != "ros1") {
          sqlite3_finalize(s);
          throw Error({f.name_}, "topic '" + text(1) + "': unsupported serialization_format '" + format +
                                     "' (expected cdr)");
        }
        if (id < 0 || id > 1000000) {
          sqlite3_finalize(s);
          throw Error({f.name_}, "topic '" + text(1) + "': topic id " + std::to_string(id) + " out of range");
        }
        const std::size_t idx =
            intern_topic(topics_, text(1), text(2), format == "ros1" ? Encoding::kRos1 : Encoding::kCdr, format);
        if (f.topic_map_.size() <= static_cast<std::size_t>(id)) f.topic_map_.resize(id + 1, SIZE_MAX);
        f.topic_map_[id] = idx;
      }
      sqlite3_finalize(s);
      if (rc != SQLITE_DONE) f.fail("cannot read table 'topics'");
      sqlite3_stmt* c = f.prepare("SELECT COUNT(*) FROM messages");
      if (sqlite3_step(c) != SQLITE_ROW) {
        sqlite3_finalize(c);
        f.fail("cannot count table 'messages'");
      }
      f.count_ = sqlite3_column_int64(c, 0);
      total_ += f.count_;
      sqlite3_finalize(c);
      f.stmt_ = f.prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id");
      step(f);
    }
    per_topic_.assign(topics_.size(), 0);
  }

  const std::vector<Topic>& topics() const override { return topics_; }
  BagFormat format() const override { return BagFormat::kRosbag2Sqlite; }
  std::vector<std::string> files() const override { return names_; }
  double progress() const override { return total_ ? static_cast<double>(read_) / total_ : 1.0; }

  bool next(Message& m) override {
    if (current_) step(*current_);  // the previous row's blob stays valid until this step
    current_ = nullptr;
    for (auto& f : files_) {
      if (!f->has_row_) continue;
      if (!current_ || sqlite3_column_int64(f->stmt_, 1) < sqlite3_column_int64(current_->stmt_, 1))
        current_ = f.get();
    }
    if (!current_) return false;
    SqliteFile& f = *current_;
    const std::int64_t topic_id = sqlite3_column_int64(f.stmt_, 0);
    if (topic_id < 0 || static_cast<std::size_t>(topic_id) >= f.topic_map_.size() || f.topic_map_[topic_id] == SIZE_MAX)
      throw Error({f.name_}, "messages row " + std::to_string(f.row_) + ": topic_id " + std::to_string(topic_id) +
                                 " is not in table 'topics'");
    m.topic = f.topic_map_[topic_id];
    m.log_time_ns = sqlite3_column_int64(f.stmt_, 1);
    const void* blob = sqlite3_column_blob(f.stmt_, 2);
    const int n = sqlite3_column_bytes(f.stmt_, 2);
    m.data = std::string_view(static_cast<const char*>(blob), static_cast<std::size_t>(n));
    m.index = per_topic_[m.topic]++;
    m.file = f.name_;
    ++read_;
    return true;
  }

 private:
  void step(SqliteFile& f) {
    const int rc = sqlite3_step(f.stmt_);
    if (rc == SQLITE_ROW) {
      f.has_row_ = true;
      ++f.row_;
    } else if (rc == SQLITE_DONE) {
      f.has_row_ = false;
    } else {
      f.fail("cannot read table 'messages' after row " + std::to_string(f.row_));
    }
  }

  std::vector<std::unique_ptr<SqliteFile>> files_;
  std::vector<std::string> names_;
  std::vector<Topic> topics_;
  std::vector<std::uint64_t> per_topic_;
  SqliteFile* current_ = nullptr;
  std::int64_t total_ = 0, read_ = 0;
};

}  // namespace

std::unique_ptr<BagReader> open_sqlite(const std::vector<std::filesystem::path>& files) {
  return std::make_unique<SqliteReader>(files);
}

}  // namespace mepnav::bag::detail
