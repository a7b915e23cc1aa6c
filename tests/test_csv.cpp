#include <gtest/gtest.h>

#include "mepnav/error.hpp"
#include "mepnav/io/atomic_file.hpp"
#include "mepnav/io/csv.hpp"
#include "test_support.hpp"

namespace mepnav::io {
namespace {

std::string error_of(const std::string& text, const char* column = nullptr) {
  return test::error_of([&] {
    CsvTable t = CsvTable::parse(text, "odometry.csv");
    if (column) t.numbers(t.column(column));
  });
}

TEST(Csv, ColumnsByNameInAnyOrderWithExtras) {
  const CsvTable t = CsvTable::parse("yaw, t ,extra,x\n0.5,1.0,zz,3\n\n0.25,2.0,q,4\r\n", "f.csv");
  ASSERT_EQ(t.rows(), 2u);
  EXPECT_DOUBLE_EQ(t.number(1, t.column("t")), 2.0);
  EXPECT_DOUBLE_EQ(t.number(0, t.column("x")), 3.0);
  EXPECT_EQ(t.line(1), 4);
}

TEST(Csv, Errors) {
  EXPECT_EQ(error_of(""), "odometry.csv: empty file: expected a header line");
  EXPECT_EQ(error_of("t,x\n1,2\n", "yaw"), "odometry.csv:1: field 'yaw': missing column");
  EXPECT_EQ(error_of("t,x\n1,abc\n", "x"), "odometry.csv:2:2: field 'x': expected a finite number, got 'abc'");
  EXPECT_EQ(error_of("t,x\n1,nan\n", "x"), "odometry.csv:2:2: field 'x': expected a finite number, got 'nan'");
  EXPECT_EQ(error_of("t,x\n1,inf\n", "x"), "odometry.csv:2:2: field 'x': expected a finite number, got 'inf'");
  EXPECT_EQ(error_of("t,x\n1,\n", "x"), "odometry.csv:2:2: field 'x': empty value, expected a number");
  EXPECT_EQ(error_of("t,x\n1,2,3\n"), "odometry.csv:2: expected 2 fields as in the header, found 3");
  EXPECT_EQ(error_of("t,t\n"), "odometry.csv:1:2: field 't': duplicate column in header");
  EXPECT_EQ(error_of("t,x\n1,\"2\"\n"), "odometry.csv:2: quoted fields are not supported");
  EXPECT_EQ(error_of("t,x\n1,1e999\n", "x"), "odometry.csv:2:2: field 'x': expected a finite number, got '1e999'");
}

TEST(Csv, MissingFile) {
  try {
    CsvTable::read("/nonexistent/odometry.csv");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "/nonexistent/odometry.csv: cannot open file (missing or unreadable)");
  }
}

TEST(AtomicFile, WritesAndReplacesWithoutLeavingTemporaries) {
  test::TempDir dir;
  const auto path = dir / "sub/out.txt";
  write_file_atomically(path, std::string("first"));
  write_file_atomically(path, std::string("second"));
  const CsvTable t = CsvTable::read(path.string());
  EXPECT_EQ(t.header().front(), "second");
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(path.parent_path())) { (void)e; ++files; }
  EXPECT_EQ(files, 1);
}

TEST(AtomicFile, FailedWriteKeepsOldFile) {
  test::TempDir dir;
  const auto path = dir / "out.txt";
  write_file_atomically(path, std::string("old"));
  EXPECT_THROW(write_file_atomically(path, [](std::ostream&) { throw Error("boom"); }), Error);
  EXPECT_EQ(CsvTable::read(path.string()).header().front(), "old");
}

}  // namespace
}  // namespace mepnav::io
