"""A success-rate bound over a fixed number of seeded episodes, decided as early as it can be:
``evaluate(stop=verdict_decided(lo, hi))`` ends a run once the episodes left cannot change
pass or fail, and ``passes`` gives that run's verdict (the full run's, episode for episode)."""

import math

EPISODES = 50


def success_range(lo, hi, episodes=EPISODES):
    """The success counts of ``episodes`` within the rate bounds ``lo..hi``."""
    return math.ceil(lo * episodes - 1e-9), math.floor(hi * episodes + 1e-9)


def verdict_decided(lo, hi, episodes=EPISODES):
    """``evaluate``'s ``stop``: true once the episodes left cannot change pass or fail."""
    least, most = success_range(lo, hi, episodes)

    def decided(outcomes):
        k, left = sum(o.success for o in outcomes), episodes - len(outcomes)
        return k > most or k + left < least or (k >= least and k + left <= most)

    return decided


def passes(successes, run, lo, hi, episodes=EPISODES):
    """Whether ``successes`` of the first ``run`` episodes pass whatever the others do."""
    least, most = success_range(lo, hi, episodes)
    return least <= successes and successes + (episodes - run) <= most
