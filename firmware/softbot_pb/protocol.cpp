#include "protocol.h"

namespace softbot {

namespace {

const char* const kErrorNames[] = {"", "BADCRC", "UNKNOWN", "ARGS", "NUMBER", "TOOLONG", "RANGE"};
const char* const kStateNames[] = {"VENTED", "ACTIVE", "WATCHDOG"};

struct Token {
  const char* p;
  size_t n;
};

bool is_digit(char c) { return c >= '0' && c <= '9'; }

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

bool token_is(const Token& t, char c) { return t.n == 1 && t.p[0] == c; }

// 1-5 decimal digits.
bool parse_uint(const Token& t, uint32_t* out) {
  if (t.n < 1 || t.n > 5) return false;
  uint32_t v = 0;
  for (size_t i = 0; i < t.n; ++i) {
    if (!is_digit(t.p[i])) return false;
    v = v * 10 + static_cast<uint32_t>(t.p[i] - '0');
  }
  *out = v;
  return true;
}

// kPa with at most one decimal: 1-4 digits, optional ".d"; result in 0.1 kPa.
bool parse_tenths(const Token& t, uint32_t* out) {
  size_t i = 0;
  uint32_t v = 0;
  while (i < t.n && is_digit(t.p[i])) {
    v = v * 10 + static_cast<uint32_t>(t.p[i] - '0');
    ++i;
  }
  if (i < 1 || i > 4) return false;
  v *= 10;
  if (i == t.n) {
    *out = v;
    return true;
  }
  if (t.n != i + 2 || t.p[i] != '.' || !is_digit(t.p[i + 1])) return false;
  *out = v + static_cast<uint32_t>(t.p[i + 1] - '0');
  return true;
}

}  // namespace

uint16_t crc16_arc(const char* data, size_t len) {
  uint16_t crc = 0;
  for (size_t i = 0; i < len; ++i) {
    crc ^= static_cast<uint8_t>(data[i]);
    for (int b = 0; b < 8; ++b) crc = (crc & 1) ? static_cast<uint16_t>((crc >> 1) ^ 0xA001) : static_cast<uint16_t>(crc >> 1);
  }
  return crc;
}

uint16_t counts_from_tenths(uint32_t tenths) {
  uint32_t c = (tenths * kDacMax + kFullScaleTenths / 2) / kFullScaleTenths;
  return static_cast<uint16_t>(c > kDacMax ? kDacMax : c);
}

uint16_t tenths_from_counts(uint16_t counts) {
  return static_cast<uint16_t>((static_cast<uint32_t>(counts) * kFullScaleTenths + kDacMax / 2) / kDacMax);
}

PressureBoard::PressureBoard(uint8_t n_channels, uint16_t hard_max_tenths, const char* fw_version)
    : n_(n_channels > kMaxChannels ? static_cast<uint8_t>(kMaxChannels) : n_channels),
      hard_max_t_(hard_max_tenths > kFullScaleTenths ? kFullScaleTenths : hard_max_tenths),
      fw_(fw_version),
      limit_t_(hard_max_t_),
      watchdog_ms_(500),
      state_(kVented),
      last_cmd_ms_(0),
      tripped_(false),
      generation_(0),
      line_len_(0),
      overflow_(false),
      reply_len_(0) {
  for (size_t i = 0; i < kMaxChannels; ++i) counts_[i] = 0;
  reply_[0] = '\0';
}

bool PressureBoard::feed(char c, uint32_t now_ms) {
  if (c == '\n') {
    bool have = false;
    if (overflow_) {
      error(kErrTooLong);
      have = true;
    } else if (line_len_ > 0) {
      handleLine(now_ms);
      have = true;
    }
    line_len_ = 0;
    overflow_ = false;
    return have;
  }
  if (c == '\r') return false;
  if (line_len_ >= kMaxLine) {
    overflow_ = true;
    return false;
  }
  line_[line_len_++] = c;
  return false;
}

bool PressureBoard::tick(uint32_t now_ms) {
  if (state_ == kActive && static_cast<uint32_t>(now_ms - last_cmd_ms_) >= watchdog_ms_) {
    bool had = false;
    for (uint8_t i = 0; i < n_; ++i) had = had || counts_[i] != 0;
    vent();
    state_ = kWatchdog;
    if (had) tripped_ = true;
    return true;
  }
  return false;
}

void PressureBoard::vent() {
  for (uint8_t i = 0; i < n_; ++i) setCount(i, 0);
}

void PressureBoard::setCount(uint8_t i, uint16_t c) {
  if (counts_[i] != c) {
    counts_[i] = c;
    ++generation_;
  }
}

void PressureBoard::handleLine(uint32_t now_ms) {
  // Checksum: the last '*' followed by exactly 4 hex digits, CRC-16/ARC of everything before it.
  size_t star = line_len_;
  for (size_t i = line_len_; i > 0; --i) {
    if (line_[i - 1] == '*') {
      star = i - 1;
      break;
    }
  }
  if (star == line_len_ || line_len_ - star - 1 != 4) return error(kErrBadCrc);
  uint32_t crc = 0;
  for (size_t i = star + 1; i < line_len_; ++i) {
    int h = hex_value(line_[i]);
    if (h < 0) return error(kErrBadCrc);
    crc = crc * 16 + static_cast<uint32_t>(h);
  }
  if (crc != crc16_arc(line_, star)) return error(kErrBadCrc);

  // Tokens separated by single spaces (empty tokens are kept: they fail as numbers).
  Token tok[kMaxTokens];
  size_t nt = 0;
  size_t start = 0;
  for (size_t i = 0; i <= star; ++i) {
    if (i == star || line_[i] == ' ') {
      if (nt == kMaxTokens) return error(kErrArgs);
      tok[nt].p = line_ + start;
      tok[nt].n = i - start;
      ++nt;
      start = i + 1;
    }
  }
  const Token& cmd = tok[0];
  size_t nargs = nt - 1;

  if (token_is(cmd, 'V')) {
    if (nargs != 0) return error(kErrArgs);
    begin();
    put("SOFTBOT-PB ");
    put(fw_);
    put(" ");
    putUint(n_);
    put(" ");
    putTenths(hard_max_t_);
    return finish();
  }
  if (token_is(cmd, 'P')) {
    if (nargs != static_cast<size_t>(1 + n_)) return error(kErrArgs);
    uint32_t seq = 0;
    if (!parse_uint(tok[1], &seq)) return error(kErrNumber);
    uint32_t v[kMaxChannels];
    for (uint8_t i = 0; i < n_; ++i) {
      if (!parse_tenths(tok[2 + i], &v[i])) return error(kErrNumber);
    }
    if (seq > 65535) return error(kErrRange);
    uint16_t limit_c = static_cast<uint16_t>(static_cast<uint32_t>(limit_t_) * kDacMax / kFullScaleTenths);
    uint32_t flags = 0;
    for (uint8_t i = 0; i < n_; ++i) {
      uint32_t t = v[i];
      if (t > limit_t_) {
        flags |= 1;
        t = limit_t_;
      }
      uint16_t c = counts_from_tenths(t);
      setCount(i, c < limit_c ? c : limit_c);
    }
    if (tripped_) {
      flags |= 2;
      tripped_ = false;
    }
    state_ = kActive;
    last_cmd_ms_ = now_ms;
    begin();
    put("A ");
    putUint(seq);
    put(" ");
    putUint(flags);
    putApplied();
    return finish();
  }
  if (token_is(cmd, 'X')) {
    if (nargs != 0) return error(kErrArgs);
    vent();
    state_ = kVented;
    begin();
    put("OK X");
    return finish();
  }
  if (token_is(cmd, 'W')) {
    if (nargs != 1) return error(kErrArgs);
    uint32_t ms = 0;
    if (!parse_uint(tok[1], &ms)) return error(kErrNumber);
    if (ms < 20 || ms > 60000) return error(kErrRange);
    watchdog_ms_ = static_cast<uint16_t>(ms);
    begin();
    put("OK W ");
    putUint(ms);
    return finish();
  }
  if (token_is(cmd, 'L')) {
    if (nargs != 1) return error(kErrArgs);
    uint32_t t = 0;
    if (!parse_tenths(tok[1], &t)) return error(kErrNumber);
    if (t > hard_max_t_) return error(kErrRange);
    limit_t_ = static_cast<uint16_t>(t);
    uint16_t limit_c = static_cast<uint16_t>(t * kDacMax / kFullScaleTenths);
    for (uint8_t i = 0; i < n_; ++i) {
      if (counts_[i] > limit_c) setCount(i, limit_c);
    }
    begin();
    put("OK L ");
    putTenths(limit_t_);
    return finish();
  }
  if (token_is(cmd, 'S')) {
    if (nargs != 0) return error(kErrArgs);
    begin();
    put("S ");
    put(kStateNames[state_]);
    put(" ");
    putTenths(limit_t_);
    put(" ");
    putUint(watchdog_ms_);
    putApplied();
    return finish();
  }
  return error(kErrUnknown);
}

void PressureBoard::begin() { reply_len_ = 0; }

void PressureBoard::put(const char* s) {
  while (*s && reply_len_ < kMaxReply - 7) reply_[reply_len_++] = *s++;
}

void PressureBoard::putUint(uint32_t v) {
  char tmp[11];
  size_t k = 0;
  do {
    tmp[k++] = static_cast<char>('0' + v % 10);
    v /= 10;
  } while (v && k < sizeof(tmp));
  while (k > 0 && reply_len_ < kMaxReply - 7) reply_[reply_len_++] = tmp[--k];
}

void PressureBoard::putTenths(uint16_t t) {
  putUint(t / 10);
  char frac[3] = {'.', static_cast<char>('0' + t % 10), '\0'};
  put(frac);
}

void PressureBoard::putApplied() {
  for (uint8_t i = 0; i < n_; ++i) {
    put(" ");
    putTenths(tenths_from_counts(counts_[i]));
  }
}

void PressureBoard::finish() {
  static const char kHex[] = "0123456789ABCDEF";
  uint16_t crc = crc16_arc(reply_, reply_len_);
  reply_[reply_len_++] = '*';
  for (int shift = 12; shift >= 0; shift -= 4) reply_[reply_len_++] = kHex[(crc >> shift) & 0xF];
  reply_[reply_len_++] = '\n';
  reply_[reply_len_] = '\0';
}

void PressureBoard::error(ErrorCode code) {
  begin();
  put("ERR ");
  putUint(static_cast<uint32_t>(code));
  put(" ");
  put(kErrorNames[code]);
  finish();
}

}  // namespace softbot
