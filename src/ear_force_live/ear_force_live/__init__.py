"""The live view: the graph's topics served to the Foxglove app over its WebSocket protocol (foxglove-sdk)."""
