"""Many seeded generators at once: `np.random.default_rng(seed)` (Gymnasium's `np_random(seed)`)
for a whole batch of seeds, in a few vectorized numpy calls instead of a constructor per seed.

A generator built here is the one `np.random.Generator(np.random.PCG64(seed))` builds, state for
state: numpy seeds PCG64 from `SeedSequence(seed).generate_state(4, uint64)`, a fixed integer hash
of the seed's 32-bit words (the hash constants below are SeedSequence's, which numpy documents as
stable across versions), then PCG's set-seed steps on the 128-bit state. Constructing a PCG64
(its SeedSequence, state arrays, lock and capsule) costs tens of microseconds; a reset seeds every
simulation, so that constructor was most of a rollout's start. Here a pool's generators are built
once and re-seeded by writing their state. tests/envs/test_seeding.py compares the states, and the
draws, with numpy's own for random seeds of every size.
"""

from __future__ import annotations

import numpy as np

__all__ = ["int_words", "pcg64_states", "reseed", "sequence_words"]

# numpy.random.bit_generator (SeedSequence): hash and mix constants
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_XSHIFT = 16
_POOL_SIZE = 4
_MASK32 = 0xFFFFFFFF
# PCG64's 128-bit LCG multiplier (pcg64.h: PCG_DEFAULT_MULTIPLIER_HIGH, _LOW)
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341
_MASK128 = (1 << 128) - 1
#: seeds below this have at most the pool's four 32-bit words of entropy (the vectorized hash)
_MAX_SEED = 1 << (32 * _POOL_SIZE)


def _hash_constants(init: int, mult: int, count: int) -> list[int]:
    """The hash constant each successive hashmix call uses (it does not depend on the data)."""
    out, const = [], init
    for _ in range(count):
        out.append(const)
        const = (const * mult) & _MASK32
    return out


def _hashmix(values: np.ndarray, const: int, next_const: int) -> np.ndarray:
    values = (values ^ np.uint32(const)) * np.uint32(next_const)
    return values ^ (values >> np.uint32(_XSHIFT))


def _mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    result = np.uint32(_MIX_MULT_L) * x - np.uint32(_MIX_MULT_R) * y
    return result ^ (result >> np.uint32(_XSHIFT))


def _hash_calls(entropy_words: int) -> int:
    """hashmix calls of SeedSequence's pool for that much entropy: one per pool word, one per
    ordered pair of pool words, one per pool word for each word beyond the pool."""
    return _POOL_SIZE * _POOL_SIZE + _POOL_SIZE * max(0, entropy_words - _POOL_SIZE)


def sequence_words(entropy: np.ndarray, count: int) -> np.ndarray:
    """(count, n) uint32: ``SeedSequence(entropy[:, k]).generate_state(count, uint32)`` for every
    column k of `entropy`, a (words, n) uint32 array of each sequence's entropy as SeedSequence
    assembles it (every int's little-endian 32-bit words, `int_words`, concatenated in order)."""
    entropy = np.asarray(entropy, np.uint32)
    words = len(entropy)
    a = _hash_constants(_INIT_A, _MULT_A, _hash_calls(words) + 1)
    b = _hash_constants(_INIT_B, _MULT_B, count + 1)
    zero = np.zeros(entropy.shape[1], np.uint32)
    with np.errstate(over="ignore"):
        calls = iter(range(len(a) - 1))
        pool = []
        for w in range(_POOL_SIZE):
            c = next(calls)
            pool.append(_hashmix(entropy[w] if w < words else zero, a[c], a[c + 1]))
        for src in range(_POOL_SIZE):
            for dst in range(_POOL_SIZE):
                if src != dst:
                    c = next(calls)
                    pool[dst] = _mix(pool[dst], _hashmix(pool[src], a[c], a[c + 1]))
        for src in range(_POOL_SIZE, words):
            for dst in range(_POOL_SIZE):
                c = next(calls)
                pool[dst] = _mix(pool[dst], _hashmix(entropy[src], a[c], a[c + 1]))
        out = np.empty((count, entropy.shape[1]), np.uint32)
        for i in range(count):
            out[i] = _hashmix(pool[i % _POOL_SIZE], b[i], b[i + 1])
    return out


def int_words(value: int) -> list[int]:
    """A non-negative int as SeedSequence takes it: its little-endian 32-bit words ([0] for 0)."""
    value = int(value)
    if value < 0:
        raise ValueError(f"entropy must be non-negative; got {value}")
    words = [value & _MASK32]
    value >>= 32
    while value:
        words.append(value & _MASK32)
        value >>= 32
    return words


def _seed_words(seeds: list[int]) -> np.ndarray:
    """(4, n) uint32: each seed's little-endian 32-bit words, zero-padded (SeedSequence pads its
    entropy to the pool with hashes of 0, the same as zero words)."""
    words = np.zeros((_POOL_SIZE, len(seeds)), np.uint32)
    if max(seeds) < 1 << 64:
        low = np.array(seeds, np.uint64)
        words[0], words[1] = low & np.uint64(_MASK32), low >> np.uint64(32)
        return words
    for k, value in enumerate(seeds):
        for w in range(_POOL_SIZE):
            words[w, k] = (value >> (32 * w)) & _MASK32
    return words


def _generated_words(seeds: list[int]) -> np.ndarray:
    """(8, n) uint32: `SeedSequence(seed).generate_state(8, uint32)` for every seed."""
    # a seed's words padded with zeros to the pool: SeedSequence hashes 0 for missing words
    return sequence_words(_seed_words(seeds), 2 * _POOL_SIZE)


def pcg64_states(seeds) -> list[tuple[int, int]]:
    """(state, inc) of `np.random.PCG64(seed)` for each non-negative int seed, as Python ints."""
    seeds = [int(s) for s in seeds]
    if any(s < 0 for s in seeds):
        raise ValueError("seeds must be non-negative ints")
    small = [s for s in seeds if s < _MAX_SEED]
    rows = iter([])
    if small:
        # generate_state(4, uint64) pairs the 32-bit words little-endian: word 2k is the low half
        halves = _generated_words(small).astype(np.uint64)
        rows = iter((halves[0::2] | (halves[1::2] << np.uint64(32))).T.tolist())
    states = []
    for seed in seeds:
        if seed < _MAX_SEED:
            v = next(rows)
        else:  # longer entropy mixes further: numpy's own hash
            v = [int(x) for x in np.random.SeedSequence(seed).generate_state(4, np.uint64)]
        initstate, initseq = (v[0] << 64) | v[1], (v[2] << 64) | v[3]
        # pcg_setseq_128_srandom_r: from state 0 one step (0 * mult + inc), add initstate, one step
        inc = ((initseq << 1) | 1) & _MASK128
        state = (((inc + initstate) & _MASK128) * _PCG_MULT + inc) & _MASK128
        states.append((state, inc))
    return states


def reseed(generators: list[np.random.Generator], seeds) -> None:
    """Put each PCG64 generator in the state `np.random.default_rng(seed)` starts from."""
    for generator, (state, inc) in zip(generators, pcg64_states(seeds), strict=True):
        generator.bit_generator.state = {
            "bit_generator": "PCG64",
            "state": {"state": state, "inc": inc},
            "has_uint32": 0,
            "uinteger": 0,
        }
