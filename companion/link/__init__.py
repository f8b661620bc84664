"""MAVLink links: URL parsing, asyncio transports (UDP, TCP, serial) and the MAVLink 2 codec."""
