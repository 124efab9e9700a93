#pragma once
// A topic type's CDR (de)serialisation without a DDS participant: what Cyclone DDS does with a sample's
// bytes when they arrive from the network (check them with dds_stream_normalize, then decode them with
// dds_stream_read_sample into the C struct idlc generated), callable on a byte buffer. The fuzz target
// tests/fuzz/fuzz_sub.cpp feeds ici-sub this way, and tests write seed samples with encode().
//
// A payload is the serialized data as it travels in an RTPS DATA submessage: a 4-byte encapsulation
// header (identifier big-endian, then options whose low 2 bits count trailing padding) and the CDR.
// Thread-compatible: one CdrType per thread, or shared read-only after construction.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <dds/dds.h>

namespace ici::dds {

class CdrType {
public:
  explicit CdrType(const dds_topic_descriptor_t &desc);
  ~CdrType();
  CdrType(const CdrType &) = delete;
  CdrType &operator=(const CdrType &) = delete;

  // Decodes one payload into *sample, which must be zero-initialised or a sample this type decoded
  // before (its buffers are reused). Returns "" or what is wrong with the bytes; either way release()
  // must be called on the sample once it is no longer needed.
  std::string decode(const uint8_t *data, size_t size, void *sample) const;
  // Frees what decode() allocated in *sample (sequences, strings) and zeroes it.
  void release(void *sample) const;
  // The payload a Cyclone writer sends for *sample: XCDR2 little-endian, with its header.
  [[nodiscard]] std::vector<uint8_t> encode(const void *sample) const;

  [[nodiscard]] size_t sampleSize() const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

} // namespace ici::dds
