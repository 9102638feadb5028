"""Messages that arrive before their episode's start event.

On a busy or replayed bus an episode's first features or beliefs can overtake its
``EpisodeEvent`` start. A service holds them here and handles them once the start arrives.
The buffer is bounded (a flood of made-up episode numbers cannot grow it): at most
``max_episodes`` episodes, ``max_per_episode`` messages each; beyond that the message is
refused (``hold`` returns False) and the caller counts it.
"""

from __future__ import annotations


class EarlyMessages:
    def __init__(self, max_episodes: int = 4, max_per_episode: int = 64):
        self.max_episodes, self.max_per_episode = max_episodes, max_per_episode
        self._held: dict[int, list] = {}

    def is_early(self, episode: int, known: list[int] | set[int] | dict) -> bool:
        """Whether a message of ``episode`` is newer than every episode started so far."""
        return not known or episode > max(known)

    def hold(self, episode: int, msg) -> bool:
        held = self._held.get(episode)
        if held is None:
            if len(self._held) >= self.max_episodes:
                highest = max(self._held)
                if episode > highest:
                    return False
                del self._held[highest]  # the nearest episodes are the ones about to start
            held = self._held[episode] = []
        if len(held) >= self.max_per_episode:
            return False
        held.append(msg)
        return True

    def release(self, episode: int) -> list:
        """The messages held for ``episode`` (which just started); older ones are dropped."""
        out = self._held.pop(episode, [])
        for e in [e for e in self._held if e < episode]:
            del self._held[e]
        return out

    def __len__(self) -> int:
        return sum(len(v) for v in self._held.values())
