"""The first pass and the adaptive refinements in one dispatch, for worker processes
(tracer/pooled.py), when the refinements' choice is local (BandRenderer.local_choice).

A span of rows (workers.EarlyChoice) is chosen once its bands and the band on each side are
written; its refinements may start once it and both neighbouring spans are chosen: a
refinement resets its pixels, and the choice of the span next to it reads the row along
their border. So a worker that has no band left traces refinements of the spans above
while the other finishes the frame's last bands, instead of waiting for the whole first
pass (docs/workers.md, "Work and cancellation").

The refinements are cut as they are handed out (bands.GuidedRefinements), by the CPU per
pixel each band's first pass measured; the cost of the spans not released yet is estimated
from the refinements' share of the released spans' first-pass cost. Items are groupings
of the same pixels in the same order per pixel (the first pass, then a refinement's reset
and strata), so the image is the one every other schedule gives.
"""

from collections import deque

from .bands import GuidedRefinements, Refinement


class BandCosts:
    """The first pass's CPU seconds per band, as the pool's timeline measured them (the
    workers' CPU, which the load does not change): glass or many lights in part of the
    frame make its pixels, and their refinements, costlier than the rest."""

    def __init__(self, bands, timeline):
        self.bands, self.timeline = bands, timeline
        self.number = {id(band): n for n, band in enumerate(bands)}
        self.cpu = {}  # band number -> its first pass's CPU seconds
        self.seen = 0  # timeline items read into cpu
        self.measured = [0.0, 0]  # CPU seconds and pixels of the bands in cpu

    def _measure(self):
        for item in self.timeline.items[self.seen:]:
            if item.stage == 0 and item.number not in self.cpu:
                self.cpu[item.number] = item.cpu
                self.measured[0] += item.cpu
                self.measured[1] += self.pixels(item.number)
        self.seen = len(self.timeline.items)

    def pixels(self, number):
        w, h = self.bands[number].size
        return max(1, w * h)

    def band(self, number):
        """A band's first-pass CPU seconds: measured, or its pixels at the measured mean."""
        self._measure()
        if number in self.cpu:
            return self.cpu[number]
        cpu, pixels = self.measured
        return self.pixels(number) * (cpu / pixels if pixels else 1.0)

    def pixel(self, item):
        """GuidedRefinements' cost of one of a refinement's pixels: its band's first-pass
        CPU per pixel."""
        number = self.number[id(item.band)]
        return self.band(number) / self.pixels(number)


class OverlappedWork:
    """What WorkerPool.dispatch hands out in one dispatch: the first pass's bands (numbers
    0 .. len(bands) - 1, in order), then refinement pieces, numbered as they are cut
    (`items` holds both). `timeline`: the pool's, whose first-pass items measure the
    bands' CPU seconds."""

    def __init__(self, bands, spans, workers, smallest, timeline):
        self.items = list(bands)
        self.band_count = len(bands)
        self.bands = deque(range(len(bands)))
        self.spans = spans  # (first, end) band numbers, EarlyChoice's
        self.costs = BandCosts(self.items[:len(bands)], timeline)
        self.released = []  # span indices whose refinements were added
        self.released_cost = 0.0  # their bands' first-pass CPU seconds
        self.shown = set()  # numbers of the items written and finished()
        self.queue = GuidedRefinements(workers, smallest, self.costs.pixel,
                                       self.unadded_cost)

    @property
    def stage(self):
        return 0 if self.bands else 1

    def __len__(self):
        return len(self.bands) + len(self.queue)

    def __bool__(self):
        return bool(self.bands) or bool(self.queue)

    def popleft(self):
        """The next band, else the next refinement piece (a new number)."""
        if self.bands:
            return self.bands.popleft()
        self.items.append(self.queue.pop())
        return len(self.items) - 1

    def release(self, span, reply):
        """EarlyChoice.release: a span's "refinements" reply, its neighbours chosen."""
        bands = self.items[:self.band_count]
        self.released.append(span)
        self.released_cost += sum(self.costs.band(n) for n in range(*self.spans[span]))
        self.queue.add([Refinement(bands[n], pixels, lens, depth)
                        for n, pixels, lens, depth in reply[1]])

    def unadded_cost(self):
        """The refinements of the spans not released yet, in BandCosts.pixel's units: their
        first-pass cost times the share the released spans' refinements had of theirs."""
        if not self.released_cost:
            return 0.0
        left = [s for s in range(len(self.spans)) if s not in self.released]
        first = sum(self.costs.band(n) for s in left for n in range(*self.spans[s]))
        return first * self.queue.total / self.released_cost

    def planned(self, choice):
        """How many items the render has so far: those handed out, those pending, and the
        refinements of the spans chosen but not released (progress, and a cancelled
        render's count)."""
        waiting = sum(len(reply[1]) for s, reply in choice.replies.items()
                      if s not in self.released)
        return len(self.items) + len(self.queue) + waiting

    def missing_bands(self, lost):
        """After a worker is lost holding the item numbers `lost`: the bands not written
        (those not sent and those it held)."""
        return sorted(set(self.bands) | {n for n in lost if n < self.band_count})

    def unshown(self, lost):
        """The items written whose finished() the loss cut short (the "written" was read,
        then a send to the lost worker failed): in the film, not yet shown."""
        sent = set(range(self.band_count)) - set(self.bands)
        sent |= set(range(self.band_count, len(self.items)))
        return sorted(sent - set(lost) - self.shown)

    def missing_refinements(self, lost, choice, choose):
        """After a worker is lost and every band is written: the refinements not written
        (pieces the workers held, pieces pending, the replies of spans chosen but not released, and
        choose(span) -> (items, refined, lens pixels) of the spans no worker chose: their
        neighbours are not released, so their rows are still the first pass's), with the
        refined and lens pixels of every span."""
        bands = self.items[:self.band_count]
        refinements = [self.items[n] for n in sorted(set(lost))
                       if n >= self.band_count] + self.queue.items()
        refined = lens = 0
        for s, span in enumerate(self.spans):
            if s in choice.replies:
                reply = choice.replies[s]
                refined, lens = refined + reply[2], lens + reply[3]
                if s not in self.released:
                    refinements += [Refinement(bands[n], pixels, lens_rays, depth)
                                    for n, pixels, lens_rays, depth in reply[1]]
            else:
                items, span_refined, span_lens = choose(span)
                refinements += items
                refined, lens = refined + span_refined, lens + span_lens
        return refinements, refined, lens
