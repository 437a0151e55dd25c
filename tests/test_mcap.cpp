// nmpcd's MCAP writer (daemon/mcap.hpp), byte by byte: the magic, every
// record's opcode and length, the CRCs, the chunking and the summary.
// (tests/js/test_mcap.mjs reads a real recording with an independent reader.)
#include <catch2/catch.hpp>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include <sys/resource.h>
#include <unistd.h>

#include "daemon/mcap.hpp"
#include "daemon/telemetry.hpp"

using nmpc::McapWriter;

namespace {

std::uint64_t le(const std::string& s, std::size_t at, int bytes) {
  std::uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(s.at(at + i));
  return v;
}

struct Record {
  int op;
  std::size_t offset;  // of the opcode
  std::string body;
};

// The records between the leading magic and the trailing one (which must end the file exactly).
std::vector<Record> walk(const std::string& f) {
  std::vector<Record> out;
  std::size_t at = 8;
  while (at + 9 <= f.size() - 8) {
    const int op = static_cast<unsigned char>(f[at]);
    const std::uint64_t n = le(f, at + 1, 8);
    REQUIRE(at + 9 + n <= f.size() - 8);
    out.push_back({op, at, f.substr(at + 9, n)});
    at += 9 + n;
  }
  REQUIRE(at == f.size() - 8);
  return out;
}

std::string written(std::uint64_t span_ns, const std::vector<std::pair<std::uint64_t, std::string>>& msgs) {
  std::FILE* f = std::tmpfile();
  {
    McapWriter w(f, span_ns);
    const auto s = w.add_schema("foxglove.PoseInFrame", "jsonschema", R"({"type":"object"})");
    const auto c = w.add_channel(s, "/nmpcd/pose", "json");
    for (const auto& [t, data] : msgs) w.message(c, t, data);
    w.finish();
  }
  std::rewind(f);
  std::string bytes;
  char b[4096];
  for (std::size_t n; (n = std::fread(b, 1, sizeof b, f)) > 0;) bytes.append(b, n);
  std::fclose(f);
  return bytes;
}

}  // namespace

TEST_CASE("MCAP: CRC-32 is zlib's (the check value of \"123456789\")") {
  CHECK(McapWriter::crc32("123456789", 9) == 0xCBF43926u);
  // In pieces, as the writer feeds it.
  CHECK(McapWriter::crc32("6789", 4, McapWriter::crc32("12345", 5)) == 0xCBF43926u);
}

TEST_CASE("MCAP: magic, records, chunks closed by log-time span, summary and CRCs") {
  const std::uint64_t s = 1000000000ull;
  const std::string f = written(s, {{0, "{\"a\":1}"}, {s / 2, "{\"a\":2}"}, {s, "{\"a\":3}"}, {s + s / 5, "{\"a\":4}"}});
  REQUIRE(f.size() > 16);
  CHECK(std::memcmp(f.data(), McapWriter::kMagic, 8) == 0);
  CHECK(std::memcmp(f.data() + f.size() - 8, McapWriter::kMagic, 8) == 0);
  const std::vector<Record> r = walk(f);
  std::vector<int> ops;
  for (const Record& x : r) ops.push_back(x.op);
  // Header, schema, channel; two chunks (the third message is 1 s after the first), each with its
  // message index; data end; summary: schema, channel, 2 chunk indexes, statistics; 4 summary offsets; footer.
  CHECK(ops == std::vector<int>{1, 3, 4, 6, 7, 6, 7, 15, 3, 4, 8, 8, 11, 14, 14, 14, 14, 2});

  // Header: profile "", library "nmpcd".
  CHECK(le(r[0].body, 0, 4) == 0);
  CHECK(r[0].body.substr(8) == "nmpcd");

  // First chunk: times 0 .. 0.5 s, CRC of its records, two messages on channel 1.
  const std::string& c = r[3].body;
  CHECK(le(c, 0, 8) == 0);
  CHECK(le(c, 8, 8) == s / 2);
  const std::uint64_t size = le(c, 16, 8);
  CHECK(le(c, 28, 4) == 0);  // compression ""
  CHECK(le(c, 32, 8) == size);
  const std::string records = c.substr(40);
  REQUIRE(records.size() == size);
  CHECK(le(c, 24, 4) == McapWriter::crc32(records.data(), records.size()));
  REQUIRE(static_cast<unsigned char>(records[0]) == 5);
  const std::uint64_t m1 = le(records, 1, 8);
  const std::string msg1 = records.substr(9, m1);
  CHECK(le(msg1, 0, 2) == 1);        // channel
  CHECK(le(msg1, 2, 4) == 0);        // sequence
  CHECK(le(msg1, 6, 8) == 0);        // log time
  CHECK(msg1.substr(22) == "{\"a\":1}");
  const std::string msg2 = records.substr(9 + m1 + 9);
  CHECK(le(msg2, 2, 4) == 1);
  CHECK(le(msg2, 6, 8) == s / 2);
  CHECK(msg2.substr(22) == "{\"a\":2}");
  // Its message index: channel 1, two entries (log time, offset in the records).
  CHECK(le(r[4].body, 0, 2) == 1);
  CHECK(le(r[4].body, 2, 4) == 32);
  CHECK(le(r[4].body, 6 + 16, 8) == s / 2);
  CHECK(le(r[4].body, 6 + 24, 8) == 9 + m1);

  // Data end: CRC of every byte before it.
  CHECK(le(r[7].body, 0, 4) == McapWriter::crc32(f.data(), r[7].offset));
  // Chunk index of the second chunk points at it.
  CHECK(le(r[11].body, 16, 8) == r[5].offset);
  CHECK(le(r[11].body, 24, 8) == 9 + r[5].body.size());
  // Statistics: 4 messages, 1 schema, 1 channel, 2 chunks, 0 .. 1.2 s.
  const std::string& st = r[12].body;
  CHECK(le(st, 0, 8) == 4);
  CHECK(le(st, 8, 2) == 1);
  CHECK(le(st, 10, 4) == 1);
  CHECK(le(st, 22, 4) == 2);
  CHECK(le(st, 26, 8) == 0);
  CHECK(le(st, 34, 8) == s + s / 5);
  // Footer: where the summary starts, and its CRC (summary .. the footer's own offsets).
  const std::string& ft = r.back().body;
  CHECK(le(ft, 0, 8) == r[8].offset);
  CHECK(le(ft, 8, 8) == r[13].offset);
  const std::size_t crc_at = r.back().offset + 9 + 16;
  CHECK(le(ft, 16, 4) == McapWriter::crc32(f.data() + r[8].offset, crc_at - r[8].offset));
}

TEST_CASE("MCAP: a writer with no messages still writes a valid file") {
  const std::string f = written(1000000000ull, {});
  std::vector<int> ops;
  for (const Record& x : walk(f)) ops.push_back(x.op);
  CHECK(ops == std::vector<int>{1, 3, 4, 15, 3, 4, 11, 14, 14, 14, 2});
}

// A file that may not grow beyond `bytes` (RLIMIT_FSIZE; SIGXFSZ ignored): a
// write beyond it fails (EFBIG) as on a full disk. Restored on destruction.
struct FileSizeLimit {
  rlimit old{};
  void (*old_handler)(int) = SIG_DFL;
  explicit FileSizeLimit(rlim_t bytes) {
    getrlimit(RLIMIT_FSIZE, &old);
    old_handler = std::signal(SIGXFSZ, SIG_IGN);
    rlimit lim = old;
    lim.rlim_cur = bytes;
    setrlimit(RLIMIT_FSIZE, &lim);
  }
  ~FileSizeLimit() {
    setrlimit(RLIMIT_FSIZE, &old);
    std::signal(SIGXFSZ, old_handler);
  }
};

std::string temp_file(const char* name) {
  const char* dir = std::getenv("TMPDIR");
  return std::string(dir && *dir ? dir : "/tmp") + "/nmpc_" + name + "_" + std::to_string(::getpid());
}

TEST_CASE("MCAP: a write the disk refuses is a failed write, also when only the flush sees it") {
  const std::string path = temp_file("full.mcap");
  std::FILE* f = std::fopen(path.c_str(), "wb");
  REQUIRE(f);
  {
    FileSizeLimit limit(0);  // not one byte more: the buffered magic fails at the constructor's flush
    McapWriter w(f);
    CHECK(w.failed());
    w.message(1, 1, "x");  // nothing more is written, nothing throws
    w.finish();
    CHECK(w.failed());
  }
  std::fclose(f);
  std::remove(path.c_str());
}

TEST_CASE("Telemetry CSV: rows the disk did not take are counted as dropped, and nothing throws") {
  const std::string path = temp_file("full.csv");
  std::remove(path.c_str());
  {
    nmpc::Telemetry t(path, 0.0);  // the header is written and flushed here
    FileSizeLimit limit(static_cast<rlim_t>(std::strlen(nmpc::Telemetry::kHeader)));
    const double m[6] = {1, 2, 3, 0, 0.1, 0};
    nmpc::TickResult r;
    for (int i = 0; i < 5; ++i) t.row(m, r, "cmd");
    for (int i = 0; i < 300 && t.dropped() < 5; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    CHECK(t.dropped() == 5);
  }
  std::remove(path.c_str());
}
