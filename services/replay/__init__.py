"""Replay of a recorded run: re-publish it on the bus, or re-evaluate it offline / in closed
loop against a world answering from the recording."""
