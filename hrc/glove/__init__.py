"""The pressure glove: firmware message format, sans-IO framer, transports, emulator."""
