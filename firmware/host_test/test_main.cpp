// Host tests of the softbot pressure-board firmware: the real sketch, protocol and output code,
// compiled with g++ against the Arduino stand-in (Arduino.h, Wire.h) and driven through SerialUSB.
//   host_test <vectors file>    exit 0 when every check passes
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "Arduino.h"
#include "Wire.h"
#include "config.h"
#include "protocol.h"

void setup();
void loop();
void watchdogSetup(void);

static int failures = 0;
static int checks = 0;

#define CHECK(cond, ...)                                   \
  do {                                                     \
    ++checks;                                              \
    if (!(cond)) {                                         \
      ++failures;                                          \
      fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
      fprintf(stderr, __VA_ARGS__);                        \
      fprintf(stderr, "\n");                               \
    }                                                      \
  } while (0)

static std::string hex4(uint16_t v) {
  char b[5];
  snprintf(b, sizeof b, "%04X", v);
  return b;
}

static std::string framed(const std::string& body) {
  return body + "*" + hex4(softbot::crc16_arc(body.data(), body.size())) + "\n";
}

// Output codes actually driven: DAC0, DAC1 and the last MCP4728 fast write (channels 2..5).
static std::vector<uint32_t> driven_codes() {
  std::vector<uint32_t> out;
  out.push_back(stub::dac_value[0]);
  out.push_back(stub::dac_value[1]);
  uint32_t ext[4] = {0, 0, 0, 0};
  for (size_t k = Wire.log.size(); k > 0; --k) {
    const TwoWire::Transmission& t = Wire.log[k - 1];
    if (t.address == SOFTBOT_MCP4728_ADDRESS && t.bytes.size() == 8 && (t.bytes[0] & 0xC0) == 0) {
      for (int i = 0; i < 4; ++i) {
        CHECK((t.bytes[2 * i] & 0xF0) == 0, "fast write channel %d has command/power-down bits set", i);
        ext[i] = static_cast<uint32_t>((t.bytes[2 * i] & 0x0F) << 8 | t.bytes[2 * i + 1]);
      }
      break;
    }
  }
  for (int i = 0; i < 4 && 2 + i < SOFTBOT_N_CHANNELS; ++i) out.push_back(ext[i]);
  return out;
}

static void pump() {
  for (int i = 0; i < 100 && SerialUSB.available() > 0; ++i) loop();
  loop();
}

static std::string unescape(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '\\' || i + 1 == s.size()) {
      out += s[i];
      continue;
    }
    char c = s[++i];
    if (c == 'r') out += '\r';
    else if (c == 'n') out += '\n';
    else if (c == 'x' && i + 2 < s.size() + 1) {
      out += static_cast<char>(strtol(s.substr(i + 1, 2).c_str(), nullptr, 16));
      i += 2;
    } else out += c;
  }
  return out;
}

static void test_units() {
  CHECK(softbot::crc16_arc("INIT:", 5) == 0xE3A5, "CRC(INIT:)");
  CHECK(softbot::crc16_arc("OKAY", 4) == 0xA896, "CRC(OKAY)");
  CHECK(softbot::crc16_arc("123456789", 9) == 0xBB3D, "CRC check value");
  CHECK(softbot::counts_from_tenths(0) == 0, "0 kPa -> 0");
  CHECK(softbot::counts_from_tenths(4000) == 4095, "400 kPa -> 4095");
  CHECK(softbot::counts_from_tenths(99999) == 4095, "saturates");
  CHECK(softbot::tenths_from_counts(4095) == 4000, "4095 -> 400 kPa");
  for (uint32_t t = 0; t <= 4000; ++t) {
    uint32_t back = softbot::tenths_from_counts(softbot::counts_from_tenths(t));
    CHECK(back + 1 >= t && back <= t + 1, "round trip %u -> %u", t, back);
    if (back + 1 < t || back > t + 1) break;
  }
}

static void test_boot() {
  watchdogSetup();
  CHECK(stub::watchdog_timeout_ms == SOFTBOT_HW_WATCHDOG_MS, "hardware watchdog enabled");
  stub::dac_value[0] = stub::dac_value[1] = 999;
  setup();
  CHECK(stub::dac_resolution == 12, "12-bit DAC resolution");
  CHECK(stub::dac_value[0] == 0 && stub::dac_value[1] == 0, "DAC0/DAC1 zero at boot");
  CHECK(Wire.begun && Wire.clock_hz == SOFTBOT_I2C_CLOCK_HZ, "I2C started");
  bool seq_zero = false;
  for (size_t k = 0; k < Wire.log.size(); ++k) {
    const TwoWire::Transmission& t = Wire.log[k];
    if (t.address == SOFTBOT_MCP4728_ADDRESS && t.bytes.size() == 9 && t.bytes[0] == 0x50) {
      seq_zero = true;
      for (int i = 0; i < 4; ++i) seq_zero = seq_zero && t.bytes[1 + 2 * i] == 0x80 && t.bytes[2 + 2 * i] == 0;
    }
  }
  CHECK(seq_zero, "MCP4728 zeroed with internal reference, EEPROM included");
  CHECK(stub::delayed_ms >= 50 && stub::delayed_ms < SOFTBOT_HW_WATCHDOG_MS, "waits out the EEPROM write, within the watchdog");
  std::vector<uint32_t> codes = driven_codes();
  for (size_t i = 0; i < codes.size(); ++i) CHECK(codes[i] == 0, "channel %zu zero at boot", i);
  unsigned long before = stub::watchdog_resets;
  loop();
  CHECK(stub::watchdog_resets > before, "loop() feeds the hardware watchdog");
}

static void run_vectors(const char* path) {
  std::ifstream f(path);
  CHECK(f.good(), "cannot open %s", path);
  std::string line, pending;
  int lineno = 0;
  while (std::getline(f, line)) {
    ++lineno;
    if (!line.empty() && line[line.size() - 1] == '\r') line.erase(line.size() - 1);
    if (line.empty() || line[0] == '#') continue;
    size_t sp = line.find(' ');
    std::string op = line.substr(0, sp), arg = sp == std::string::npos ? "" : line.substr(sp + 1);
    pending += SerialUSB.take_output();
    if (op == "t" || op == ">" || op == ">>") {
      CHECK(pending.empty(), "line %d: unexpected reply before it: %s", lineno, pending.c_str());
      pending.clear();
    }
    if (op == "t") {
      stub::now_ms = strtoul(arg.c_str(), nullptr, 10);
      loop();
    } else if (op == ">") {
      SerialUSB.inject(framed(arg));
      pump();
    } else if (op == ">>") {
      SerialUSB.inject(unescape(arg) + "\n");
      pump();
    } else if (op == "<") {
      size_t nl = pending.find('\n');
      CHECK(nl != std::string::npos, "line %d: expected reply '%s', got nothing", lineno, arg.c_str());
      if (nl == std::string::npos) continue;
      std::string got = pending.substr(0, nl);
      pending.erase(0, nl + 1);
      size_t star = got.rfind('*');
      CHECK(star != std::string::npos, "line %d: reply without CRC: %s", lineno, got.c_str());
      if (star == std::string::npos) continue;
      std::string body = got.substr(0, star), crc = got.substr(star + 1);
      CHECK(crc == hex4(softbot::crc16_arc(body.data(), body.size())), "line %d: reply CRC wrong: %s", lineno, got.c_str());
      CHECK(body == arg, "line %d: expected '%s', got '%s'", lineno, arg.c_str(), body.c_str());
    } else if (op == "=") {
      std::istringstream in(arg);
      std::vector<uint32_t> want;
      uint32_t v;
      while (in >> v) want.push_back(v);
      std::vector<uint32_t> got = driven_codes();
      CHECK(want.size() == got.size(), "line %d: %zu expected codes for %zu channels", lineno, want.size(), got.size());
      for (size_t i = 0; i < want.size() && i < got.size(); ++i)
        CHECK(want[i] == got[i], "line %d: channel %zu drives %u, expected %u", lineno, i, got[i], want[i]);
    } else if (op == "-") {
      CHECK(pending.empty(), "line %d: expected no reply, got %s", lineno, pending.c_str());
    } else {
      CHECK(false, "line %d: unknown vector op '%s'", lineno, op.c_str());
    }
  }
  pending += SerialUSB.take_output();
  CHECK(pending.empty(), "replies left over at the end: %s", pending.c_str());
}

int main(int argc, char** argv) {
  test_units();
  test_boot();
  if (argc > 1) run_vectors(argv[1]);
  printf("%d checks, %d failures\n", checks, failures);
  return failures == 0 ? 0 : 1;
}
