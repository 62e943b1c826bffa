// SOFTBOT-PB/1 protocol logic: line framing, CRC-16/ARC, commands, clamp and watchdog.
// Portable C++ (no Arduino headers): compiled into the sketch and, on the host, into the tests.
// The Python twin is softbot_cli/plants/hardware/firmware_model.py; both replay
// firmware/test_vectors.txt.
#ifndef SOFTBOT_PB_PROTOCOL_H
#define SOFTBOT_PB_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace softbot {

const size_t kMaxLine = 96;       // bytes of a line without '\n' (longer: ERR 5 TOOLONG)
const size_t kMaxReply = 128;
const size_t kMaxChannels = 8;
const size_t kMaxTokens = 12;
const uint16_t kFullScaleTenths = 4000;  // 400.0 kPa <-> 10 V <-> DAC count 4095
const uint16_t kDacMax = 4095;

enum ErrorCode { kErrBadCrc = 1, kErrUnknown = 2, kErrArgs = 3, kErrNumber = 4, kErrTooLong = 5, kErrRange = 6 };
enum State { kVented = 0, kActive = 1, kWatchdog = 2 };

uint16_t crc16_arc(const char* data, size_t len);
uint16_t counts_from_tenths(uint32_t tenths);
uint16_t tenths_from_counts(uint16_t counts);

class PressureBoard {
 public:
  PressureBoard(uint8_t n_channels, uint16_t hard_max_tenths, const char* fw_version);

  // One received byte. Returns true when a reply line (with '*CRC\n') is ready in reply().
  bool feed(char c, uint32_t now_ms);
  const char* reply() const { return reply_; }
  size_t replyLength() const { return reply_len_; }

  // Watchdog: vents when ACTIVE and no valid P for watchdog_ms. Returns true when it vented.
  bool tick(uint32_t now_ms);

  const uint16_t* counts() const { return counts_; }  // ideal DAC counts, 0..4095 = 0..400 kPa
  uint8_t channels() const { return n_; }
  State state() const { return state_; }
  uint16_t limitTenths() const { return limit_t_; }
  uint16_t watchdogMs() const { return watchdog_ms_; }
  uint32_t generation() const { return generation_; }  // bumps whenever counts change

 private:
  void handleLine(uint32_t now_ms);
  void vent();
  void setCount(uint8_t i, uint16_t c);
  void begin();
  void put(const char* s);
  void putUint(uint32_t v);
  void putTenths(uint16_t t);
  void putApplied();
  void finish();
  void error(ErrorCode code);

  uint8_t n_;
  uint16_t hard_max_t_;
  const char* fw_;
  uint16_t limit_t_;
  uint16_t watchdog_ms_;
  uint16_t counts_[kMaxChannels];
  State state_;
  uint32_t last_cmd_ms_;
  bool tripped_;
  uint32_t generation_;
  char line_[kMaxLine];
  size_t line_len_;
  bool overflow_;
  char reply_[kMaxReply];
  size_t reply_len_;
};

}  // namespace softbot

#endif
