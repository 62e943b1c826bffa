# Host build and test of the pressure-board firmware (no Arduino toolchain needed):
#   make test            build with g++ against host_test/ stand-ins, replay test_vectors.txt
#   make test BUILD=/tmp/x
# The sketch itself is built for the board with the Arduino IDE / arduino-cli (board: Arduino Due
# (Native USB Port)): arduino-cli compile --fqbn arduino:sam:arduino_due_x softbot_pb
CXX ?= g++
CXXFLAGS ?= -std=c++11 -O1 -Wall -Wextra -Werror -pedantic
BUILD ?= build
SKETCH := softbot_pb
SOURCES := host_test/arduino_stub.cpp host_test/test_main.cpp $(SKETCH)/protocol.cpp $(SKETCH)/outputs.cpp
HEADERS := host_test/Arduino.h host_test/Wire.h $(SKETCH)/config.h $(SKETCH)/protocol.h $(SKETCH)/outputs.h

.PHONY: test clean

test: $(BUILD)/host_test
	$(BUILD)/host_test test_vectors.txt

$(BUILD)/host_test: $(SOURCES) $(HEADERS) $(SKETCH)/$(SKETCH).ino
	mkdir -p $(BUILD)
	$(CXX) $(CXXFLAGS) -Ihost_test -I$(SKETCH) $(SOURCES) -x c++ $(SKETCH)/$(SKETCH).ino -o $@

clean:
	rm -rf $(BUILD)
