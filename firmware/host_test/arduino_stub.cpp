#include "Arduino.h"
#include "Wire.h"

SerialStub SerialUSB;
SerialStub Serial;
TwoWire Wire;

namespace stub {
unsigned long now_ms = 0;
int dac_resolution = 8;
uint32_t dac_value[2] = {0, 0};
uint32_t watchdog_timeout_ms = 0;
unsigned long watchdog_resets = 0;
unsigned long delayed_ms = 0;
}  // namespace stub

unsigned long millis() { return stub::now_ms; }
void delay(unsigned long ms) { stub::delayed_ms += ms; }
void analogWriteResolution(int bits) { stub::dac_resolution = bits; }
void analogWrite(uint32_t pin, uint32_t value) {
  if (pin == DAC0) stub::dac_value[0] = value;
  if (pin == DAC1) stub::dac_value[1] = value;
}
void watchdogEnable(uint32_t timeout_ms) { stub::watchdog_timeout_ms = timeout_ms; }
void watchdogReset() { ++stub::watchdog_resets; }

void SerialStub::begin(unsigned long b) { baud = b; }
int SerialStub::available() { return static_cast<int>(in_.size() - pos_); }
int SerialStub::read() {
  if (pos_ >= in_.size()) return -1;
  return static_cast<unsigned char>(in_[pos_++]);
}
size_t SerialStub::write(const uint8_t* data, size_t n) {
  out_.append(reinterpret_cast<const char*>(data), n);
  return n;
}
void SerialStub::inject(const std::string& bytes) {
  in_.erase(0, pos_);
  pos_ = 0;
  in_ += bytes;
}
std::string SerialStub::take_output() {
  std::string s;
  s.swap(out_);
  return s;
}

void TwoWire::begin() { begun = true; }
void TwoWire::setClock(uint32_t hz) { clock_hz = hz; }
void TwoWire::beginTransmission(uint8_t address) {
  current_.address = address;
  current_.bytes.clear();
  open_ = true;
}
size_t TwoWire::write(uint8_t byte) {
  if (!open_) return 0;
  current_.bytes.push_back(byte);
  return 1;
}
uint8_t TwoWire::endTransmission() {
  if (!open_) return 4;
  log.push_back(current_);
  open_ = false;
  return 0;
}
