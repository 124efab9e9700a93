#include "drivers/dds/cdr_sample.h"

#include <cstring>
#include <stdexcept>

#include <fmt/format.h>

#include <dds/ddsi/ddsi_cdrstream.h>
#include <dds/ddsi/ddsi_serdata_default.h>

namespace ici::dds {

namespace {

// Encapsulation identifiers (DDS-XTypes 7.6.3.1.2), as the big-endian first two bytes of a payload.
constexpr uint16_t kCdrBe = 0x0000, kCdrLe = 0x0001, kPlCdrBe = 0x0002, kPlCdrLe = 0x0003, kCdr2Be = 0x0006,
                   kCdr2Le = 0x0007, kDCdr2Be = 0x0008, kDCdr2Le = 0x0009, kPlCdr2Be = 0x000a, kPlCdr2Le = 0x000b;
enum class Format { Plain, Delimited, ParameterList };

// The top-level type's encoding, from its first op (idlc: DLC appendable, PLC mutable, else final).
Format formatOf(const uint32_t *ops) {
  switch (ops[0] & DDS_OP_MASK) {
  case DDS_OP_DLC:
    return Format::Delimited;
  case DDS_OP_PLC:
    return Format::ParameterList;
  default:
    return Format::Plain;
  }
}


// Cyclone DDS 0.10.2 accepts an @appendable sample that ends early (a writer with an older, shorter
// version of the type: XTypes allows it) and gives the missing members their default values when it
// reads the sample; but defaulting a missing member whose type is itself an @appendable struct
// (Tile.grid, Tile.first_frame, ScanEvent.grid: GridSpec, FrameRef) reaches abort() in
// dds_stream_skip_default (found by fuzz_sub, docs/fuzzing.md). So before reading, walk the top-level
// members of the normalized XCDR2 data and refuse a sample whose delimiter ends before such a member.
// Returns "" or the reason. Members of the types idlc emits for icid's IDL: primitives, enums, bounded
// and unbounded strings, sequences of those or of structs, nested structs.
std::string checkNestedMembersPresent(const uint8_t *d, uint32_t size, const uint32_t *ops) {
  if ((ops[0] & DDS_OP_MASK) != DDS_OP_DLC || size < 4) return "";
  auto u32 = [&](uint32_t at) {
    uint32_t v;
    std::memcpy(&v, d + at, 4);
    return v;
  };
  const uint64_t end = 4 + static_cast<uint64_t>(u32(0));
  uint64_t pos = 4;
  auto align = [&](uint64_t a) { pos = (pos + a - 1) / a * a; };
  int member = 0;
  for (const uint32_t *op = ops + 1; (*op & DDS_OP_MASK) == DDS_OP_ADR; ++member) {
    const uint32_t insn = *op;
    const auto type = DDS_OP_TYPE(insn), sub = DDS_OP_SUBTYPE(insn);
    if (pos >= end) {
      if (type == DDS_OP_VAL_EXT && (op[DDS_OP_ADR_JSR(op[2])] & DDS_OP_MASK) != DDS_OP_RTS &&
          (op[DDS_OP_ADR_JSR(op[2])] & DDS_OP_MASK) == DDS_OP_DLC)
        return fmt::format("CDR: the sample ends before member {}, a nested @appendable struct (a shorter version "
                           "of the type; Cyclone DDS 0.10 cannot default it)",
                           member);
      // Absent, defaulted safely; so is every later member unless it is a nested struct: keep looking.
    }
    auto prim = [](int t) -> uint64_t {
      switch (t) {
      case DDS_OP_VAL_1BY: case DDS_OP_VAL_BLN: return 1;
      case DDS_OP_VAL_2BY: return 2;
      case DDS_OP_VAL_4BY: case DDS_OP_VAL_ENU: return 4;
      case DDS_OP_VAL_8BY: return 8;
      default: return 0;
      }
    };
    const bool present = pos < end && pos + 4 <= size;
    switch (type) {
    case DDS_OP_VAL_1BY: case DDS_OP_VAL_BLN: case DDS_OP_VAL_2BY: case DDS_OP_VAL_4BY: case DDS_OP_VAL_8BY:
      if (present) {
        const uint64_t n = prim(type);
        align(std::min<uint64_t>(n, 4));
        pos += n;
      }
      op += 2;
      break;
    case DDS_OP_VAL_ENU:
      if (present) {
        const uint64_t n = DDS_OP_TYPE_SZ(insn);
        align(n);
        pos += n;
      }
      op += 3;
      break;
    case DDS_OP_VAL_STR: case DDS_OP_VAL_BST:
      if (present) {
        align(4);
        pos += 4 + (pos + 4 <= size ? u32(static_cast<uint32_t>(pos)) : 0);
      }
      op += type == DDS_OP_VAL_STR ? 2 : 3;
      break;
    case DDS_OP_VAL_SEQ: case DDS_OP_VAL_BSQ: {
      const uint64_t n = prim(sub);
      if (present) {
        align(4);
        const uint64_t count = pos + 4 <= size ? u32(static_cast<uint32_t>(pos)) : 0;
        pos += 4;
        if (n) { // primitives: count, then the elements
          align(std::min<uint64_t>(n, 4));
          pos += count * n;
        } else { // anything else: DHEADER, count, elements; the DHEADER says how long
          pos += count; // the first word read was the DHEADER: the byte length after it
        }
      }
      const int words = n ? 2 : (sub == DDS_OP_VAL_BST || sub == DDS_OP_VAL_ENU) ? 3 : 4;
      op += words + (type == DDS_OP_VAL_BSQ ? 1 : 0);
      break;
    }
    case DDS_OP_VAL_EXT:
      if (present) {
        if ((op[DDS_OP_ADR_JSR(op[2])] & DDS_OP_MASK) != DDS_OP_DLC) return ""; // a final struct: stop here
        align(4);
        pos += 4 + (pos + 4 <= size ? u32(static_cast<uint32_t>(pos)) : 0);
      }
      op += 3;
      break;
    default:
      return ""; // a member kind icid's types do not use: not judged
    }
  }
  return "";
}

} // namespace

struct CdrType::Impl {
  ddsi_sertype_default type{};
  Format format = Format::Plain;
  std::vector<ddsi_sertype_default_desc_key_t> keys;
};

CdrType::CdrType(const dds_topic_descriptor_t &desc) : impl_(std::make_unique<Impl>()) {
  // The fields of ddsi_sertype_default that the stream functions read, filled as Cyclone's own
  // ddsi_sertype_default_init (not exported by libddsc) fills them from the descriptor.
  ddsi_sertype_default &st = impl_->type;
  st.type.size = desc.m_size;
  st.type.align = desc.m_align;
  st.type.flagset = desc.m_flagset;
  impl_->keys.resize(desc.m_nkeys);
  for (uint32_t i = 0; i < desc.m_nkeys; ++i) impl_->keys[i] = {desc.m_keys[i].m_offset, desc.m_keys[i].m_idx};
  st.type.keys.nkeys = desc.m_nkeys;
  st.type.keys.keys = impl_->keys.data();
  st.type.ops.nops = dds_stream_countops(desc.m_ops, desc.m_nkeys, desc.m_keys);
  st.type.ops.ops = const_cast<uint32_t *>(desc.m_ops);
  impl_->format = formatOf(desc.m_ops);
  st.encoding_format = impl_->format == Format::Plain       ? 0
                       : impl_->format == Format::Delimited ? 1
                                                            : 2; // CDR_ENC_FORMAT_*
  st.write_encoding_version = 2;
  if (!(desc.m_flagset & DDS_TOPIC_NO_OPTIMIZE)) {
    st.opt_size_xcdr1 = impl_->format == Format::Plain ? dds_stream_check_optimize(&st.type, 1) : 0;
    st.opt_size_xcdr2 = dds_stream_check_optimize(&st.type, 2);
  }
}

CdrType::~CdrType() = default;

size_t CdrType::sampleSize() const { return impl_->type.type.size; }

std::string CdrType::decode(const uint8_t *data, size_t size, void *sample) const {
  if (size < 4) return fmt::format("payload: {} bytes (expected a 4-byte encapsulation header and data)", size);
  if (size > UINT32_MAX) return fmt::format("payload: {} bytes (too large)", size);
  const uint16_t id = static_cast<uint16_t>((data[0] << 8) | data[1]);
  const uint32_t padding = data[3] & 3u;
  uint32_t xcdr = 0;
  Format format = Format::Plain;
  bool little = false;
  switch (id) {
  case kCdrBe: case kCdrLe: xcdr = 1; format = Format::Plain; break;
  case kPlCdrBe: case kPlCdrLe: xcdr = 1; format = Format::ParameterList; break;
  case kCdr2Be: case kCdr2Le: xcdr = 2; format = Format::Plain; break;
  case kDCdr2Be: case kDCdr2Le: xcdr = 2; format = Format::Delimited; break;
  case kPlCdr2Be: case kPlCdr2Le: xcdr = 2; format = Format::ParameterList; break;
  default: return fmt::format("encapsulation: identifier 0x{:04x} (unknown)", id);
  }
  little = (id & 1u) != 0;
  if (format != impl_->format)
    return fmt::format("encapsulation: identifier 0x{:04x} does not match the type's extensibility", id);
  const uint32_t body = static_cast<uint32_t>(size - 4);
  if (padding > body) return fmt::format("encapsulation: {} padding bytes in {} bytes of data", padding, body);
  // Normalising works in place (byte swapping): on a copy, aligned as Cyclone's receive buffers are.
  std::vector<uint64_t> copy((body + 7) / 8 + 1);
  std::memcpy(copy.data(), data + 4, body);
  uint32_t actual = 0;
  const bool swap = little != (DDSRT_ENDIAN == DDSRT_LITTLE_ENDIAN);
  if (!dds_stream_normalize(copy.data(), body - padding, swap, xcdr, &impl_->type, false, &actual))
    return fmt::format("CDR: {} bytes of XCDR{} rejected by dds_stream_normalize (malformed for {})", body - padding,
                       xcdr, "the topic type");
  if (xcdr == 2 && impl_->format == Format::Delimited)
    if (auto bad = checkNestedMembersPresent(reinterpret_cast<const uint8_t *>(copy.data()), actual,
                                             impl_->type.type.ops.ops);
        !bad.empty())
      return bad;
  dds_istream_t is;
  dds_istream_init(&is, actual, copy.data(), xcdr);
  dds_stream_read_sample(&is, sample, &impl_->type);
  dds_istream_fini(&is);
  return "";
}

void CdrType::release(void *sample) const {
  dds_stream_free_sample(sample, impl_->type.type.ops.ops);
  std::memset(sample, 0, impl_->type.type.size);
}

std::vector<uint8_t> CdrType::encode(const void *sample) const {
  dds_ostream_t os;
  dds_ostream_init(&os, 0, 2);
  if (!dds_stream_write_sample(&os, sample, &impl_->type)) {
    dds_ostream_fini(&os);
    throw std::invalid_argument("CDR: the sample cannot be serialized (a bound exceeded)");
  }
  const uint16_t id = impl_->format == Format::Plain       ? kCdr2Le
                      : impl_->format == Format::Delimited ? kDCdr2Le
                                                           : kPlCdr2Le;
  const uint32_t pad = (4 - os.m_index % 4) % 4;
  std::vector<uint8_t> out(4 + static_cast<size_t>(os.m_index) + pad, 0);
  out[0] = static_cast<uint8_t>(id >> 8);
  out[1] = static_cast<uint8_t>(id & 0xff);
  out[3] = static_cast<uint8_t>(pad);
  if (os.m_index) std::memcpy(out.data() + 4, os.m_buffer, os.m_index);
  dds_ostream_fini(&os);
  return out;
}

} // namespace ici::dds
