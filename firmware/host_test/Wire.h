// Host stand-in for the Arduino Wire (I2C) library: records every transmission.
#ifndef SOFTBOT_HOST_WIRE_H
#define SOFTBOT_HOST_WIRE_H

#include <stdint.h>

#include <vector>

class TwoWire {
 public:
  void begin();
  void setClock(uint32_t hz);
  void beginTransmission(uint8_t address);
  size_t write(uint8_t byte);
  uint8_t endTransmission();
  // test side
  struct Transmission {
    uint8_t address;
    std::vector<uint8_t> bytes;
  };
  std::vector<Transmission> log;
  uint32_t clock_hz = 0;
  bool begun = false;

 private:
  Transmission current_;
  bool open_ = false;
};

extern TwoWire Wire;

#endif
