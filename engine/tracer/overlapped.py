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
        self.timeline = timeline
        self.number = {id(band): n for n, band in enumerate(bands)}
        self.band_cpu = {}  # band number -> its first pass's CPU seconds
        self.seen = 0  # timeline items read into band_cpu
        self.released = []  # span indices whose refinements were added
        self.released_cost = 0.0  # their bands' first-pass CPU seconds
        self.shown = set()  # numbers of the items written and finished()
        self.queue = GuidedRefinements(workers if workers > 1 else 1, smallest,
                                       self.pixel_cost, self.unadded_cost)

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
        self._measure()
        bands = self.items[:self.band_count]
        self.released.append(span)
        self.released_cost += sum(self.band_cost(n) for n in range(*self.spans[span]))
        self.queue.add([Refinement(bands[n], pixels, lens, depth)
                        for n, pixels, lens, depth in reply[1]])

    def _measure(self):
        for item in self.timeline.items[self.seen:]:
            if item.stage == 0:
                self.band_cpu[item.number] = item.cpu
        self.seen = len(self.timeline.items)

    def band_cost(self, number):
        """A band's first-pass CPU seconds: measured, or its pixels at the measured mean."""
        if number in self.band_cpu:
            return self.band_cpu[number]
        measured = sum(self.band_cpu.values())
        pixels = sum(self._pixels(n) for n in self.band_cpu)
        return self._pixels(number) * (measured / pixels if pixels else 1.0)

    def _pixels(self, number):
        w, h = self.items[number].size
        return max(1, w * h)

    def pixel_cost(self, item):
        """GuidedRefinements' cost of one of a refinement's pixels: its band's first-pass
        CPU per pixel (every band of a released span is written, so measured)."""
        number = self.number[id(item.band)]
        return self.band_cost(number) / self._pixels(number)

    def unadded_cost(self):
        """The refinements of the spans not released yet, in pixel_cost's units: their
        first-pass cost times the share the released spans' refinements had of theirs."""
        if not self.released_cost:
            return 0.0
        self._measure()
        left = [s for s in range(len(self.spans)) if s not in self.released]
        first = sum(self.band_cost(n) for s in left for n in range(*self.spans[s]))
        return first * self.queue.total / self.released_cost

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
