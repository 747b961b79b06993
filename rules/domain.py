"""Domain knowledge: what the edgel matcher's diagnostics say about a candidate.

Knowledge held here (thesis ch. 7): the matcher's intermediate data -- how
many edgels a channel found, how many were left unmatched because no partner
was similar, how many because several were, how long the test took -- tell
an experienced vision engineer which way to move a candidate.  Each rule
below is one such piece of advice, read from the running means of a
candidate's diagnostics (Candidate.diagnostics; keys ``ch<k>.edgels`` etc.,
k = 1 the coarsest channel, ``pixels`` the tile's area, ``time`` and ``t0``
the charged time and the objective's limit).

How the rules take part in a generation episode without disturbing Table
5.2's order: rules 1-3 choose C_ref as the thesis says; when the episode
reaches rule 4's turn (``step="widest"``) and C_ref is well-tested, a
domain rule whose diagnosis holds for C_ref fires first (its rank is
above the generation band) and proposes the transform its advice names,
consuming the episode.  If that point is already explored it says so and
leaves the episode to rules 4-7.  A rule's proposal is a fixed function of
C_ref, so it acts on one candidate once; the child it makes may earn the
same advice again once it is well-tested, which is how advice is followed
step by step.

Rules that need the matcher's similarity thresholds in the space
(``teacher tune --tune-matcher``) stay silent without them; every rule stays
silent for an algorithm whose space has no ``sigma``/``low``/``high``.
"""

from __future__ import annotations

from knowledge_base.expert import AS, MATCH, TEST, P, Rule
from knowledge_base.facts import Candidate, Episode, Policy, Proposal, Shape
from knowledge_base.ranks import rank
from knowledge_base.space import Params

# A channel is busy when its edgels cover this share of the tile: edgels that
# dense are mostly texture and noise, and crowd each other's search windows.
BUSY_SHARE = 0.18
# A test is near the time limit when it takes this share of t0 (Eq 5.1: the
# penalty is about 0.5 at t0 and falls fast after it).
NEAR_LIMIT = 0.8
OVER_LIMIT = 1.0
# Ambiguous / dissimilar: that share of a channel's edgels left unmatched for the reason.
AMBIGUOUS_SHARE = 0.22
DISSIMILAR_SHARE = 0.5
# The finest channel adds almost nothing when its matches are fewer than this
# share of the matched pixels (an upper bound on the density lost by dropping it).
IDLE_SHARE = 0.15
# Threshold moves are relative (a threshold of 2 and one of 40 are moved alike);
# blur moves by one parameter scale; a new coarser channel blurs this much more.
THRESHOLD_FACTOR = 1.5
SIMILARITY_FACTOR = 1.25
COARSER_FACTOR = 1.5
# A point is unexplored when no candidate lies within this share of the radius
# (the same test Table 5.2's rules 6 and 7 use).
UNEXPLORED_SHARE = 0.25


# ------------------------------------------------------------ diagnoses

def _channels(diag) -> int:
    return int(diag.get("channels", 0)) if diag else 0


def _share(diag, key: str, of: str) -> float:
    total = diag.get(of, 0.0) if diag else 0.0
    return diag.get(key, 0.0) / total if total > 0 else 0.0


def busy_channel(diag) -> int | None:
    """The channel (1 = coarsest) whose edgels cover the largest share of the tile,
    if that share is at least BUSY_SHARE."""
    if not diag or diag.get("pixels", 0) <= 0:
        return None
    shares = [(_share(diag, f"ch{k}.edgels", "pixels"), k) for k in range(1, _channels(diag) + 1)]
    if not shares:
        return None
    share, k = max(shares)
    return k if share >= BUSY_SHARE else None


def time_share(diag) -> float:
    """The charged time of a test as a share of the objective's limit t0 (0 if unknown)."""
    if not diag or diag.get("t0", 0) <= 0 or "time" not in diag:
        return 0.0
    return diag["time"] / diag["t0"]


def slowest_channel(diag) -> int | None:
    n = _channels(diag)
    if n == 0:
        return None
    return max(range(1, n + 1), key=lambda k: (diag.get(f"ch{k}.seconds", 0.0), -k))


def ambiguous_in_front(diag) -> bool:
    """The coarsest channel leaves many edgels unmatched for ambiguity: its full
    search window offers several similar partners."""
    return _channels(diag) >= 1 and _share(diag, "ch1.ambiguous", "ch1.edgels") >= AMBIGUOUS_SHARE


def ambiguous_overall(diag) -> bool:
    return _channels(diag) >= 1 and _share(diag, "ambiguous", "edgels") >= AMBIGUOUS_SHARE


def dissimilar_overall(diag) -> bool:
    return _channels(diag) >= 1 and _share(diag, "dissimilar", "edgels") >= DISSIMILAR_SHARE


def dissimilar_finest(diag) -> bool:
    n = _channels(diag)
    return n >= 1 and _share(diag, f"ch{n}.dissimilar", f"ch{n}.edgels") >= DISSIMILAR_SHARE


def idle_finest(diag) -> bool:
    """A candidate of two or more channels whose finest channel matches fewer than
    IDLE_SHARE of the matched pixels."""
    n = _channels(diag)
    return n >= 2 and _share(diag, f"ch{n}.matched", "matched_pixels") < IDLE_SHARE


def _stereo(space) -> dict[str, int] | None:
    """Positions of sigma, low, high in a channel, or None for another algorithm."""
    index = {p.name: i for i, p in enumerate(space.channel)}
    if not {"sigma", "low", "high"} <= set(index):
        return None
    return index


# ---------------------------------------------------------------- rules

def _episode():
    """Rule 4's turn in an episode whose C_ref is settled, when the domain rules have
    the turn (rules/turns.py; an empty turn is everyone's)."""
    return AS.ep << Episode(eid=MATCH.eid, step="widest", ref=MATCH.ref,
                            turn=P(lambda t: t in ("", "domain")))


def _ref():
    """C_ref, well-tested, with its parameters and diagnostics."""
    return Candidate(cid=MATCH.ref, well_tested=True, params=MATCH.params, diagnostics=MATCH.diag)


def _stereo_space():
    """The edgel matcher's channels (sigma, low, high), with the channel-count limits."""
    return Shape(stereo=True, min_channels=MATCH.fewest, max_channels=MATCH.most)


def _similarity_space():
    """The matcher's similarity thresholds are in the space (``--tune-matcher``)."""
    return Shape(similarity=True)


class DomainKnowledge:
    def _domain_propose(self, ep, eid: int, ref: int, params: Params, point: Params | None,
                        rule: str, because: str) -> bool:
        """Consume the episode with ``point`` (repaired into the space) if it is unexplored;
        otherwise say so and leave the episode to Table 5.2's rules 4-7."""
        if point is not None:
            try:
                point = self.space.repair(point)
                point = self.space.check(point)
            except ValueError:
                point = None
        radius = self.one_fact(Policy)["radius"]
        if point is None or point == params or not self.space.unexplored(
                point, self.known_points(), UNEXPLORED_SHARE * radius):
            # Said once per rule and candidate: later episodes would only repeat it.
            where = "stays put" if point is None or point == params else \
                f"gives {self.space.format(point)}, explored already"
            self.note_once(("domain declined", rule, ref),
                           f"{rule}: {because}, but the advice {where}; Table 5.2 continues",
                           cids=[ref], episode=eid)
            return False
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref, rule=rule,
                                  because=f"{rule}: {because}"))
        self.note(f"{rule}: {because}; propose {self.space.format(point)}", cids=[ref],
                  episode=eid)
        return True

    def _domain_channel(self, params: Params, k: int, **moves) -> Params:
        """``params`` with channel k (1 = coarsest) changed: name -> function of the old value."""
        index = _stereo(self.space)
        chans = [list(ch) for ch in params.channels]
        for name, fn in moves.items():
            chans[k - 1][index[name]] = fn(chans[k - 1][index[name]])
        return Params(tuple(tuple(ch) for ch in chans), params.shared)

    def _domain_shared(self, params: Params, **moves) -> Params:
        names = [p.name for p in self.space.shared]
        values = list(params.shared)
        for name, fn in moves.items():
            values[names.index(name)] = fn(values[names.index(name)])
        return Params(params.channels, tuple(values))

    def _domain_scale(self, name: str) -> float:
        return next(p.scale for p in self.space.channel if p.name == name)

    # -- structure: drop or add channels ------------------------------------

    @Rule(_episode(), _ref(), _stereo_space(),
          TEST(lambda params, fewest: params.n_channels > fewest),
          TEST(lambda diag: _channels(diag) >= 2 and time_share(diag) >= OVER_LIMIT),
          salience=rank("domain_drop_finest_over_limit"))
    def domain_drop_finest_over_limit(self, ep, eid, ref, params, diag):
        """A candidate of several channels that runs past the time limit t0: drop its finest
        channel, the most expensive one, so the penalty of Eq 5.1 stops eating its density."""
        point = Params(params.channels[:-1], params.shared)
        self._domain_propose(ep, eid, ref, params, point, "domain_drop_finest_over_limit",
                             f"C{ref} takes {time_share(diag):.2f} t0 with "
                             f"{params.n_channels} channels; drop the finest")

    @Rule(_episode(), _ref(), _stereo_space(),
          TEST(lambda params, fewest: params.n_channels > fewest),
          TEST(lambda diag: idle_finest(diag)),
          salience=rank("domain_drop_idle_finest"))
    def domain_drop_idle_finest(self, ep, eid, ref, params, diag):
        """A finest channel that adds almost nothing (its matches are under 15% of the matched
        pixels) costs time for no density: propose the candidate without it."""
        n = params.n_channels
        share = _share(diag, f"ch{n}.matched", "matched_pixels")
        point = Params(params.channels[:-1], params.shared)
        self._domain_propose(ep, eid, ref, params, point, "domain_drop_idle_finest",
                             f"C{ref}'s finest channel matches only {share:.0%} of its pixels")

    @Rule(_episode(), _ref(), _stereo_space(),
          TEST(lambda params, most: params.n_channels < most),
          TEST(lambda diag: ambiguous_in_front(diag) and time_share(diag) < NEAR_LIMIT),
          salience=rank("domain_coarser_channel_in_front"))
    def domain_coarser_channel_in_front(self, ep, eid, ref, params, diag):
        """Many ambiguous matches in the coarsest channel, with time to spare: put a coarser
        channel in front, whose few strong edgels narrow the search windows behind it."""
        index = _stereo(self.space)
        first = params.channels[0]
        sigma = first[index["sigma"]]
        front = list(first)
        front[index["sigma"]] = max(sigma * COARSER_FACTOR, sigma + self._domain_scale("sigma"))
        point = Params((tuple(front),) + params.channels, params.shared)
        share = _share(diag, "ch1.ambiguous", "ch1.edgels")
        self._domain_propose(ep, eid, ref, params, point, "domain_coarser_channel_in_front",
                             f"{share:.0%} of C{ref}'s coarsest edgels are ambiguous")

    # -- one channel: thresholds and blur ------------------------------------

    @Rule(_episode(), _ref(), _stereo_space(), TEST(lambda diag: time_share(diag) >= NEAR_LIMIT),
          salience=rank("domain_blur_slow_channel"))
    def domain_blur_slow_channel(self, ep, eid, ref, params, diag):
        """A test near the time limit: blur its slowest channel more, which finds fewer,
        stronger edgels and compares fewer pairs."""
        k = slowest_channel(diag)
        step = self._domain_scale("sigma")
        point = self._domain_channel(params, k, sigma=lambda s: s + step)
        self._domain_propose(ep, eid, ref, params, point, "domain_blur_slow_channel",
                             f"C{ref} takes {time_share(diag):.2f} t0; channel {k} is slowest")

    @Rule(_episode(), _ref(), _stereo_space(), TEST(lambda diag: busy_channel(diag) is not None),
          salience=rank("domain_raise_busy_thresholds"))
    def domain_raise_busy_thresholds(self, ep, eid, ref, params, diag):
        """A channel whose edgels cover a large share of the tile (18% or more) finds texture
        and noise: raise its hysteresis thresholds by half."""
        k = busy_channel(diag)
        share = _share(diag, f"ch{k}.edgels", "pixels")
        point = self._domain_channel(params, k, low=lambda v: max(v * THRESHOLD_FACTOR, v + 0.5),
                                     high=lambda v: max(v * THRESHOLD_FACTOR, v + 1.0))
        self._domain_propose(ep, eid, ref, params, point, "domain_raise_busy_thresholds",
                             f"C{ref}'s channel {k} puts edgels on {share:.0%} of the tile")

    @Rule(_episode(), _ref(), _stereo_space(), TEST(lambda diag: dissimilar_finest(diag)),
          salience=rank("domain_less_blur_dissimilar"))
    def domain_less_blur_dissimilar(self, ep, eid, ref, params, diag):
        """Half or more of the finest channel's edgels find no similar partner: blur it less,
        so gradients are sharper and both views' edgels agree in place and strength."""
        n = params.n_channels
        step = self._domain_scale("sigma")
        point = self._domain_channel(params, n, sigma=lambda s: s - step)
        share = _share(diag, f"ch{n}.dissimilar", f"ch{n}.edgels")
        self._domain_propose(ep, eid, ref, params, point, "domain_less_blur_dissimilar",
                             f"{share:.0%} of C{ref}'s finest edgels have no similar partner")

    # -- the matcher's similarity thresholds (--tune-matcher) ------------------

    @Rule(_episode(), _ref(), _similarity_space(), TEST(lambda diag: ambiguous_overall(diag)),
          salience=rank("domain_tighter_similarity"))
    def domain_tighter_similarity(self, ep, eid, ref, params, diag):
        """Many ambiguous matches overall: tighten the gradient and orientation similarity
        thresholds, so fewer partners pass and more edgels have exactly one."""
        point = self._domain_shared(params, gradient=lambda v: v / SIMILARITY_FACTOR,
                                    orientation=lambda v: v / SIMILARITY_FACTOR)
        share = _share(diag, "ambiguous", "edgels")
        self._domain_propose(ep, eid, ref, params, point, "domain_tighter_similarity",
                             f"{share:.0%} of C{ref}'s edgels are ambiguous")

    @Rule(_episode(), _ref(), _similarity_space(), TEST(lambda diag: dissimilar_overall(diag)),
          salience=rank("domain_looser_similarity"))
    def domain_looser_similarity(self, ep, eid, ref, params, diag):
        """Half or more of the edgels find no similar partner: loosen the gradient and
        orientation similarity thresholds."""
        point = self._domain_shared(params, gradient=lambda v: v * SIMILARITY_FACTOR,
                                    orientation=lambda v: v * SIMILARITY_FACTOR)
        share = _share(diag, "dissimilar", "edgels")
        self._domain_propose(ep, eid, ref, params, point, "domain_looser_similarity",
                             f"{share:.0%} of C{ref}'s edgels have no similar partner")

