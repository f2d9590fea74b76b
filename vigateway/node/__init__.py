"""The gateway node: the asyncio runtime of the vehicle interface."""
