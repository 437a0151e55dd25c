#include "daemon/mcap.hpp"

#include <algorithm>
#include <array>

namespace nmpc {

namespace {

// Little-endian fields, as the spec writes every integer.
void u8(std::string& s, std::uint8_t v) { s.push_back(static_cast<char>(v)); }
void u16(std::string& s, std::uint16_t v) {
  for (int i = 0; i < 2; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
}
void u32(std::string& s, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
}
void u64(std::string& s, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
}
// String and Bytes with a uint32 length; Map and Array with a uint32 byte length.
void str(std::string& s, const std::string& v) {
  u32(s, static_cast<std::uint32_t>(v.size()));
  s += v;
}

std::array<std::uint32_t, 256> crc_table() {
  std::array<std::uint32_t, 256> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[i] = c;
  }
  return t;
}

}  // namespace

std::uint32_t McapWriter::crc32(const void* data, std::size_t n, std::uint32_t crc) {
  static const std::array<std::uint32_t, 256> table = crc_table();
  const auto* p = static_cast<const unsigned char*>(data);
  crc = ~crc;
  for (std::size_t i = 0; i < n; ++i) crc = table[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

McapWriter::McapWriter(std::FILE* f, std::uint64_t chunk_span_ns, std::size_t chunk_bytes)
    : f_(f), chunk_span_ns_(chunk_span_ns), chunk_bytes_(chunk_bytes) {
  write(std::string(kMagic, sizeof kMagic));
  std::string h;
  str(h, "");  // profile: none of the well-known ones (no ROS)
  str(h, "nmpcd");
  write(record(kHeader, h));
  flush();
}

std::string McapWriter::record(Op op, const std::string& body) const {
  std::string r;
  r.reserve(9 + body.size());
  u8(r, op);
  u64(r, body.size());
  r += body;
  return r;
}

// A buffered write fails only here when the disk is full: counted as a failed write.
void McapWriter::flush() {
  if (!failed_ && std::fflush(f_) != 0) failed_ = true;
}

void McapWriter::write(const std::string& bytes, bool data_section) {
  if (failed_) return;
  if (std::fwrite(bytes.data(), 1, bytes.size(), f_) != bytes.size()) {
    failed_ = true;
    return;
  }
  if (data_section) data_crc_ = crc32(bytes.data(), bytes.size(), data_crc_);
  offset_ += bytes.size();
}

std::uint16_t McapWriter::add_schema(const std::string& name, const std::string& encoding, const std::string& data) {
  const auto id = static_cast<std::uint16_t>(schemas_.size() + 1);
  std::string b;
  u16(b, id);
  str(b, name);
  str(b, encoding);
  str(b, data);
  schemas_.push_back(record(kSchema, b));
  write(schemas_.back());
  return id;
}

std::uint16_t McapWriter::add_channel(std::uint16_t schema_id, const std::string& topic,
                                      const std::string& message_encoding) {
  const auto id = static_cast<std::uint16_t>(channels_.size() + 1);
  std::string b;
  u16(b, id);
  u16(b, schema_id);
  str(b, topic);
  str(b, message_encoding);
  u32(b, 0);  // metadata: an empty map
  channels_.push_back(record(kChannel, b));
  write(channels_.back());
  flush();
  return id;
}

void McapWriter::message(std::uint16_t channel, std::uint64_t log_time_ns, const std::string& data) {
  if (finished_) return;
  // Closed only between two log times: the messages of one tick stay in one chunk.
  if (!chunk_.empty() && log_time_ns > chunk_end_ns_ &&
      (log_time_ns - chunk_start_ns_ >= chunk_span_ns_ || chunk_.size() >= chunk_bytes_))
    close_chunk();
  if (chunk_.empty()) chunk_start_ns_ = chunk_end_ns_ = log_time_ns;
  chunk_start_ns_ = std::min(chunk_start_ns_, log_time_ns);
  chunk_end_ns_ = std::max(chunk_end_ns_, log_time_ns);
  std::string b;
  u16(b, channel);
  u32(b, sequence_[channel]++);
  u64(b, log_time_ns);  // log time
  u64(b, log_time_ns);  // publish time: the same clock
  b += data;
  chunk_index_[channel].emplace_back(log_time_ns, chunk_.size());
  chunk_ += record(kMessage, b);
  if (message_count_ == 0) first_ns_ = last_ns_ = log_time_ns;
  first_ns_ = std::min(first_ns_, log_time_ns);
  last_ns_ = std::max(last_ns_, log_time_ns);
  ++message_count_;
  ++channel_counts_[channel];
}

void McapWriter::close_chunk() {
  if (chunk_.empty()) return;
  ChunkIndex ci{chunk_start_ns_, chunk_end_ns_, offset_, 0, chunk_.size(), {}, 0};
  std::string b;
  u64(b, chunk_start_ns_);
  u64(b, chunk_end_ns_);
  u64(b, chunk_.size());  // uncompressed size
  u32(b, crc32(chunk_.data(), chunk_.size()));
  str(b, "");  // compression: none
  u64(b, chunk_.size());  // records: uint64-prefixed bytes
  b += chunk_;
  const std::string rec = record(kChunk, b);
  write(rec);
  ci.length = rec.size();
  const std::uint64_t index_start = offset_;
  for (const auto& [channel, entries] : chunk_index_) {
    std::string m;
    u16(m, channel);
    u32(m, static_cast<std::uint32_t>(16 * entries.size()));
    for (const auto& [t, off] : entries) {
      u64(m, t);
      u64(m, off);
    }
    ci.index_offsets[channel] = offset_;
    write(record(kMessageIndex, m));
  }
  ci.index_length = offset_ - index_start;
  chunks_.push_back(ci);
  chunk_.clear();
  chunk_index_.clear();
  flush();  // a kill after this loses nothing of it
}

void McapWriter::finish() {
  if (finished_) return;
  close_chunk();
  finished_ = true;
  std::string de;
  u32(de, data_crc_);
  write(record(kDataEnd, de), false);
  // Summary: one group per record kind, each named by a Summary Offset record.
  const std::uint64_t summary_start = offset_;
  std::uint32_t summary_crc = 0;
  std::vector<std::array<std::uint64_t, 3>> groups;  // opcode, start, length
  auto group = [&](Op op, const std::vector<std::string>& records) {
    if (records.empty()) return;
    const std::uint64_t start = offset_;
    for (const std::string& r : records) {
      write(r, false);
      summary_crc = crc32(r.data(), r.size(), summary_crc);
    }
    groups.push_back({op, start, offset_ - start});
  };
  group(kSchema, schemas_);
  group(kChannel, channels_);
  std::vector<std::string> indexes;
  for (const ChunkIndex& c : chunks_) {
    std::string b;
    u64(b, c.start_ns);
    u64(b, c.end_ns);
    u64(b, c.offset);
    u64(b, c.length);
    u32(b, static_cast<std::uint32_t>(10 * c.index_offsets.size()));
    for (const auto& [channel, off] : c.index_offsets) {
      u16(b, channel);
      u64(b, off);
    }
    u64(b, c.index_length);
    str(b, "");
    u64(b, c.uncompressed);  // compressed size: the same, uncompressed
    u64(b, c.uncompressed);
    indexes.push_back(record(kChunkIndex, b));
  }
  group(kChunkIndex, indexes);
  std::string st;
  u64(st, message_count_);
  u16(st, static_cast<std::uint16_t>(schemas_.size()));
  u32(st, static_cast<std::uint32_t>(channels_.size()));
  u32(st, 0);  // attachments
  u32(st, 0);  // metadata
  u32(st, static_cast<std::uint32_t>(chunks_.size()));
  u64(st, first_ns_);
  u64(st, last_ns_);
  u32(st, static_cast<std::uint32_t>(10 * channel_counts_.size()));
  for (const auto& [channel, n] : channel_counts_) {
    u16(st, channel);
    u64(st, n);
  }
  group(kStatistics, {record(kStatistics, st)});
  const std::uint64_t offsets_start = offset_;
  for (const auto& g : groups) {
    std::string b;
    u8(b, static_cast<std::uint8_t>(g[0]));
    u64(b, g[1]);
    u64(b, g[2]);
    const std::string r = record(kSummaryOffset, b);
    write(r, false);
    summary_crc = crc32(r.data(), r.size(), summary_crc);
  }
  // Footer: its CRC covers the summary, the offsets and the footer up to the CRC itself.
  std::string fb;
  u64(fb, summary_start);
  u64(fb, offsets_start);
  std::string footer_head;
  u8(footer_head, kFooter);
  u64(footer_head, fb.size() + 4);
  footer_head += fb;
  summary_crc = crc32(footer_head.data(), footer_head.size(), summary_crc);
  u32(footer_head, summary_crc);
  write(footer_head, false);
  write(std::string(kMagic, sizeof kMagic), false);
  flush();
}

}  // namespace nmpc
