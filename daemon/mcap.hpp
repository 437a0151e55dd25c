// A small MCAP writer (https://mcap.dev/spec): what nmpcd's recordings need,
// no more. Uncompressed chunks, a message index per chunk and channel, and a
// summary (schemas, channels, chunk indexes, statistics, summary offsets) with
// the footer at finish().
//
//   <magic><Header><Schema...><Channel...><Chunk><MessageIndex...><Chunk>...
//   <DataEnd><summary><summary offsets><Footer><magic>
//
// Schemas and channels go out first, outside the chunks, so that a file cut
// short (the process killed) still reads with a streaming reader up to its
// last whole chunk. A chunk is closed (written and flushed) once its messages
// span chunk_span_ns of log time or hold chunk_bytes (closed before a message
// with a later log time: messages that share one stay together): what a kill loses is the
// open chunk. CRCs (CRC-32, as zlib): each chunk's records, the data section
// (from the file's first byte to the DataEnd record) and the summary.
//
// Not thread-safe: one writer thread (daemon/telemetry.cpp) owns it.
#pragma once

#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace nmpc {

class McapWriter {
 public:
  static constexpr char kMagic[8] = {'\x89', 'M', 'C', 'A', 'P', '0', '\r', '\n'};
  enum Op : std::uint8_t {
    kHeader = 0x01, kFooter = 0x02, kSchema = 0x03, kChannel = 0x04, kMessage = 0x05, kChunk = 0x06,
    kMessageIndex = 0x07, kChunkIndex = 0x08, kStatistics = 0x0B, kSummaryOffset = 0x0E, kDataEnd = 0x0F
  };

  // f: opened for writing, empty; owned by the caller (closed after finish()).
  // Writes the magic and the Header (profile "", library "nmpcd").
  McapWriter(std::FILE* f, std::uint64_t chunk_span_ns = 1000000000ull, std::size_t chunk_bytes = 1u << 20);
  // Schema and channel ids count from 1; register them all before the first message.
  std::uint16_t add_schema(const std::string& name, const std::string& encoding, const std::string& data);
  std::uint16_t add_channel(std::uint16_t schema_id, const std::string& topic, const std::string& message_encoding);
  // Appends to the open chunk (closing it first when it is full).
  void message(std::uint16_t channel, std::uint64_t log_time_ns, const std::string& data);
  void close_chunk();  // writes the open chunk and its message indexes, flushes; nothing if empty
  void finish();       // close_chunk, DataEnd, summary, footer, magic; flushes
  std::uint64_t bytes() const { return offset_; }
  std::uint64_t messages() const { return message_count_; }
  bool failed() const { return failed_; }  // a write failed (disk full): nothing more is written

  static std::uint32_t crc32(const void* data, std::size_t n, std::uint32_t crc = 0);

 private:
  struct ChunkIndex {
    std::uint64_t start_ns, end_ns, offset, length, uncompressed;
    std::map<std::uint16_t, std::uint64_t> index_offsets;
    std::uint64_t index_length;
  };
  void write(const std::string& bytes, bool data_section = true);
  void flush();
  std::string record(Op op, const std::string& body) const;

  std::FILE* f_;
  const std::uint64_t chunk_span_ns_;
  const std::size_t chunk_bytes_;
  std::uint64_t offset_ = 0;
  std::uint32_t data_crc_ = 0;
  bool failed_ = false, finished_ = false;
  std::vector<std::string> schemas_, channels_;  // their records, again in the summary
  // The open chunk: its records, time span, and per channel (log time, offset in records).
  std::string chunk_;
  std::uint64_t chunk_start_ns_ = 0, chunk_end_ns_ = 0;
  std::map<std::uint16_t, std::vector<std::pair<std::uint64_t, std::uint64_t>>> chunk_index_;
  std::vector<ChunkIndex> chunks_;
  std::map<std::uint16_t, std::uint32_t> sequence_;
  std::map<std::uint16_t, std::uint64_t> channel_counts_;
  std::uint64_t message_count_ = 0, first_ns_ = 0, last_ns_ = 0;
};

}  // namespace nmpc
