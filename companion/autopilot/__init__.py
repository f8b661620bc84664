"""The autopilot side: flavours (PX4, ArduPilot), decoded events, and the backends that talk
to the vehicle (pymavlink, mavsdk) behind one small interface (backend.Backend)."""
