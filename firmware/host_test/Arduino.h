// Host stand-in for the Arduino (Due) API: just what the softbot firmware uses, recorded for tests.
#ifndef SOFTBOT_HOST_ARDUINO_H
#define SOFTBOT_HOST_ARDUINO_H

#include <stddef.h>
#include <stdint.h>

#include <string>

// Due pin numbers of the two DAC outputs (variant.h).
const uint32_t DAC0 = 66;
const uint32_t DAC1 = 67;

unsigned long millis();
void delay(unsigned long ms);
void analogWriteResolution(int bits);
void analogWrite(uint32_t pin, uint32_t value);
void watchdogEnable(uint32_t timeout_ms);
void watchdogReset();

class SerialStub {
 public:
  void begin(unsigned long baud);
  int available();
  int read();
  size_t write(const uint8_t* data, size_t n);
  // test side
  void inject(const std::string& bytes);
  std::string take_output();
  unsigned long baud = 0;

 private:
  std::string in_;
  size_t pos_ = 0;
  std::string out_;
};

extern SerialStub SerialUSB;
extern SerialStub Serial;

namespace stub {
extern unsigned long now_ms;
extern int dac_resolution;
extern uint32_t dac_value[2];  // last analogWrite to DAC0, DAC1
extern uint32_t watchdog_timeout_ms;
extern unsigned long watchdog_resets;
extern unsigned long delayed_ms;  // total of delay() calls (the clock does not move)
}  // namespace stub

#endif
