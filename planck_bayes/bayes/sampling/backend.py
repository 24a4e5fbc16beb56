"""A resumable emcee chain in one HDF5 file.

emcee runs each chunk of steps in memory (planck_bayes/bayes/sampling/driver.py);
:class:`ChainFile` then appends the chunk once to resizable datasets and
stores, in the same file, everything a resume needs. The file keeps emcee's
layout, so ``emcee.backends.HDFBackend(path, read_only=True)`` reads it
(``get_chain``, ``get_log_prob``, ``iteration``, ``accepted``,
``random_state``).

Layout: one group, ``mcmc`` (W walkers, ndim parameters)::

    chain                   float64 (steps, W, ndim), resizable
    log_prob                float64 (steps, W), resizable
    tau_history             float64 (checks, ndim), resizable: tau at each check
    tau_history_steps       int64 (checks,): the step count of each check
    chunk_ends              int64 (chunks,), resizable: the step count after each append
    chunk_crc32             uint32 (chunks,), resizable: CRC-32 of each append's rows
                            (the chain's bytes, then log_prob's, little-endian)
    resume_scalars          float64 (2, 7): per slot, steps, checks, converged,
                            emcee's random state's pos, has_gauss, cached_gaussian,
                            and chunks
    resume_random_keys      uint32 (2, 624): per slot, the Mersenne Twister keys
    resume_accepted         float64 (2, W): per slot, accepted proposals per walker
    resume_crc32            uint32 (2,): per slot, CRC-32 of the slot and of the
                            committed rows of tau_history, tau_history_steps,
                            chunk_ends and chunk_crc32
    attrs:
    planck_bayes_commit     int: the slot in use (-1: none yet); the commit, written last
    planck_bayes_identity   JSON, sorted keys: what defines the run (digests of the
                            inputs, model switches, priors, names, walkers, seed, the
                            sampling settings but max_steps)
    planck_bayes_layout     2, the version of this layout (1: without checksums)
    emcee's own (HDFBackend): dataset accepted, attrs iteration, random_state_0..4,
    nwalkers, ndim, has_blobs, version: a mirror of the slot in use

The walkers' last positions and log-probabilities are row ``steps - 1``
of ``chain`` and ``log_prob``. Everything after the creation is
written in place (fixed-size datasets, numeric attributes), so the file
stays about the size of its data.

Interruption: a chunk is appended in one opening of the file: the new rows,
their checksum and the new checks beyond the committed ones, then the state
and its checksum in the slot not in use, flushed to disk; then the commit,
one integer; then emcee's mirror. What lies beyond the committed ``steps``,
``checks`` and ``chunks`` is ignored when read
and cut off at the next append, so a process killed while sampling
(nearly all of its time) or while writing loses at most the running chunk;
a kill between the commit and the mirror leaves emcee's reader one chunk
behind until the next append. The file is created whole: its first chunk is
built in memory, written to a temporary file beside it, which is then
renamed (a kill before leaves only the temporary, which the next run
removes).

A full disk (or a file size limit, ``ulimit -f``) costs the running chunk
and nothing else: before HDF5 opens the file for an append, the room the
append can take (its rows' new HDF5 chunks, those of the small tables, and
64 KiB for the chunk indexes, eight times the most measured) is allocated at the
file's end (``posix_fallocate``, or zeros written); if it cannot be,
nothing is written and the append raises ``OSError`` naming the file, which
stays readable at its last commit. HDF5 itself never meets a failed write:
after one it leaves a file it cannot open (its superblock counting bytes
never written) or crashes the process. It cuts the unused room off when it
closes the file. The first chunk, in memory, fails in a plain write of its
temporary, which is removed. HDF5 has no transactions: a kill inside the
millisecond of a write, or an I/O error other than a want of room (a failing
disk), can still, rarely, leave a file h5py cannot open.

Reading (a resume, or a finished run read back) checks the slot's CRC-32,
every committed chunk's, and that every committed value is finite: a
flipped byte is refused naming the chunk's rows, a NaN or an infinite value
naming its row (:class:`InputError`), where emcee would go on from them. The
checksums are written with the rows and the state, before the commit, so a
kill or a full disk costs them nothing more.

A file written for another identity is refused, naming the first
difference (a key ending in ``_sha256`` is the digest of the input the
rest of its name names: ``ring_table_sha256``, "another ring table"); so
is an HDF5 file that is not such a chain, and a chain of another layout
(an older version's, without checksums) as such (:class:`InputError`).
"""

from __future__ import annotations

import io
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planck_bayes.errors import InputError

__all__ = ["ChainFile", "Checkpoint", "identity_difference", "check_chain_file"]

LAYOUT = 2  # 2: checksums of the rows and of the state
_MAX_CHUNK_BYTES = 1 << 20  # HDF5 chunks of at most 1 MiB (h5py's advice: 10 KiB - 1 MiB)


@dataclass
class Checkpoint:
    """The state of a run after ``steps`` steps: what a resume needs.

    Attributes
    ----------
    steps : int
    accepted : ndarray, shape (walkers,)
        Accepted proposals per walker over the ``steps`` steps.
    random_state : tuple
        emcee's ``numpy.random.RandomState.get_state()`` after the last step.
    history : list of (int, ndarray of shape (ndim,))
        The step count and tau of every convergence check.
    converged : bool
    """

    steps: int
    accepted: np.ndarray
    random_state: tuple
    history: list = field(default_factory=list)
    converged: bool = False


def identity_difference(stored: dict, current: dict):
    """The first key (sorted) whose value differs, as (key, stored, current), or None."""
    for key in sorted(set(stored) | set(current)):
        if stored.get(key) != current.get(key):
            return key, stored.get(key), current.get(key)
    return None


def _difference_text(stored: dict, current: dict, key, old, new) -> str:
    """Why a chain of identity ``stored`` is not the run ``current``: a key
    one of them lacks (another version's identity), a digest (a key ending
    in ``_sha256``, of the input the rest of the key names), or a value."""
    if (key in stored) != (key in current):
        return (f"written by another version of planck_bayes (its identity "
                f"{'has' if key in stored else 'lacks'} {key!r})")
    if key.endswith("_sha256"):
        return f"written for another {key[:-7].replace('_', ' ')} (sha256 {old}, now {new})"
    return f"written for another configuration: {key} was {old!r}, now {new!r}"


def _not_a_chain(path, f=None, group="mcmc") -> InputError:
    import h5py

    g = None if f is None else f.get(group)
    layout = g.attrs.get("planck_bayes_layout") if isinstance(g, h5py.Group) else None
    if layout is not None and layout != LAYOUT:
        age = "an older" if layout < LAYOUT else "a newer"
        return InputError("chain file", str(path),
                          f"a chain written by {age} version of planck_bayes (layout {layout}, "
                          f"this version reads layout {LAYOUT}, whose rows carry checksums); "
                          "use another --run name, or delete the file")
    return InputError("chain file", str(path),
                      f"an HDF5 file that is not a planck_bayes chain of layout {LAYOUT} "
                      "(another file, or a chain of an older version); "
                      "use another --run name, or delete the file")


def _le(a, dtype) -> bytes:
    """The bytes of ``a`` as ``dtype`` little-endian, C order: what a checksum covers."""
    return np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()


def _rows_crc32(chain, log_prob) -> int:
    """CRC-32 of a chunk's rows: its chain's bytes, then its log_prob's."""
    return zlib.crc32(_le(log_prob, "f8"), zlib.crc32(_le(chain, "f8")))


def _state_crc32(scalars, keys, accepted, taus, tau_steps, ends, crcs) -> int:
    """CRC-32 of a slot's state and of the committed tables it counts."""
    crc = 0
    for a, dtype in ((scalars, "f8"), (keys, "u4"), (accepted, "f8"), (taus, "f8"),
                     (tau_steps, "i8"), (ends, "i8"), (crcs, "u4")):
        crc = zlib.crc32(_le(a, dtype), crc)
    return crc


def _corrupted(path, what) -> InputError:
    return InputError("chain file", str(path),
                      f"corrupted: {what}; delete the file (or use another --run name) to "
                      "sample again")


def _verify(path, chain, log_prob, ends, crcs) -> None:
    """Refuse committed rows whose checksum does not match, or that are not finite."""
    start = 0
    for end, crc in zip(ends, crcs):
        end = int(end)
        if _rows_crc32(chain[start:end], log_prob[start:end]) != int(crc):
            raise _corrupted(path, f"rows {start}-{end - 1} of its chain do not match their "
                                   "checksum")
        start = end
    if start != len(chain):
        raise _corrupted(path, f"rows {start}-{len(chain) - 1} of its chain have no checksum")
    for name, rows in (("chain", chain), ("log_prob", log_prob)):
        bad = ~np.isfinite(rows.reshape(len(rows), -1)).all(axis=1)
        if bad.any():
            first = int(np.argmax(bad))
            kind = "NaN" if np.isnan(rows[first]).any() else "an infinite value"
            raise _corrupted(path, f"row {first} of its {name} holds {kind} "
                                   f"({int(bad.sum())} such rows of {len(rows)})")


def _open(path):
    import h5py

    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise InputError("chain file", str(path), f"not a readable HDF5 file ({exc})") from None


def _is_chain(f, group) -> bool:
    import h5py

    g = f.get(group)
    return (isinstance(g, h5py.Group) and g.attrs.get("planck_bayes_layout") == LAYOUT
            and "planck_bayes_identity" in g.attrs)


def check_chain_file(path, *, group: str = "mcmc") -> None:
    """Refuse, before any sampling, an existing ``path`` that is not a
    chain file of this layout, or whose committed rows or state do not
    match their checksums or hold NaN or infinite values (absent is fine:
    it will be created).

    Raises
    ------
    InputError
        Not an HDF5 file, an HDF5 file that is not such a chain, a chain
        of another layout, a corrupted chain (naming the rows).
    """
    path = Path(path)
    if not path.exists():
        return
    with _open(path) as f:
        if not _is_chain(f, group):
            raise _not_a_chain(path, f, group)
        _committed(path, f[group])


def _committed(path, g):
    """What the group ``g`` of the chain file ``path`` holds, verified:
    None (never committed), or (chain, log_prob, :class:`Checkpoint`)."""
    try:
        return _read_committed(path, g)
    except InputError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, IndexError) as exc:  # HDF5's structure
        reason = str(exc).split("\n")[0] or type(exc).__name__
        raise _corrupted(path, f"unreadable ({reason})") from None


def _read_committed(path, g):
    slot = int(g.attrs["planck_bayes_commit"])
    if slot < 0:  # created, never committed
        return None
    scalars = g["resume_scalars"][slot]
    steps, checks, converged, pos, has_gauss, cached, chunks = scalars
    n, k, m = int(steps), int(checks), int(chunks)
    keys = g["resume_random_keys"][slot]
    accepted = g["resume_accepted"][slot]
    taus = g["tau_history"][:k]
    at = g["tau_history_steps"][:k]
    ends, crcs = g["chunk_ends"][:m], g["chunk_crc32"][:m]
    if _state_crc32(scalars, keys, accepted, taus, at, ends, crcs) != int(g["resume_crc32"][slot]):
        raise _corrupted(path, f"its resume state (slot {slot}) does not match its checksum")
    chain = g["chain"][:n]
    log_prob = g["log_prob"][:n]
    _verify(path, chain, log_prob, ends, crcs)
    history = [(int(s), t) for s, t in zip(at, taus)]
    random_state = ("MT19937", keys, int(pos), int(has_gauss), float(cached))
    return chain, log_prob, Checkpoint(steps=n, accepted=accepted, random_state=random_state,
                                       history=history, converged=bool(converged))


def _plain(obj):
    """JSON-safe and comparable: tuples as lists, numpy scalars as Python."""
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


class ChainFile:
    """Storage of a resumable chain (layout in the module docstring).

    Parameters
    ----------
    path : path
        The HDF5 file (created on the first :meth:`append`).
    identity : dict, optional
        What defines the data and the model (e.g. a digest of the
        detections, the model switches, the priors); the sampler adds its
        own settings (:func:`planck_bayes.bayes.sampling.driver.sample`).
    group : str
        HDF5 group of the chain (emcee's default ``mcmc``).
    """

    def __init__(self, path, identity: dict | None = None, *, group: str = "mcmc"):
        self.path = Path(path)
        self.identity = _plain(dict(identity or {}))
        self.group = group
        self._bound = None

    def __repr__(self):
        return f"ChainFile({str(self.path)!r})"

    def read(self, run_identity: dict):
        """Bind the file to a run; return what it holds for that run.

        Parameters
        ----------
        run_identity : dict
            The sampler's part of the identity (merged with ``identity``).

        Returns
        -------
        None, or (chain, log_prob, checkpoint)
            None when the file does not exist yet (or holds no step); else
            the committed chain (steps, walkers, ndim), log_prob (steps,
            walkers) and :class:`Checkpoint`. The file is only read.

        Raises
        ------
        InputError
            The file is not an HDF5 file, not a chain of this layout, or a
            chain written for another identity; committed rows or state
            that do not match their checksum (naming the rows), or rows
            holding NaN or infinite values.
        """
        ident = _plain({**self.identity, **run_identity})
        self._bound = ident
        if not self.path.exists():
            return None
        with _open(self.path) as f:
            if not _is_chain(f, self.group):
                raise _not_a_chain(self.path, f, self.group)
            g = f[self.group]
            stored = json.loads(g.attrs["planck_bayes_identity"])
            diff = identity_difference(stored, ident)
            if diff is not None:
                raise InputError("chain file", str(self.path),
                                 f"{_difference_text(stored, ident, *diff)} "
                                 "(use another --run name, or delete the file)")
            return _committed(self.path, g)

    def append(self, chain: np.ndarray, log_prob: np.ndarray, checkpoint: Checkpoint) -> None:
        """Append rows and commit ``checkpoint`` (which counts them).

        Parameters
        ----------
        chain : ndarray, shape (n, walkers, ndim)
        log_prob : ndarray, shape (n, walkers)
        checkpoint : Checkpoint
            The state after the new rows: ``checkpoint.steps`` is the
            number of committed rows afterwards; its history may have
            grown by the checks of these rows.

        Raises
        ------
        OSError
            No room for the rows (a full disk, a file size limit), named by
            the file; nothing of them is committed and the file is left
            readable at its last commit.
        """
        import h5py

        if self._bound is None:
            raise RuntimeError("ChainFile.read(run_identity) must come before append")
        if not self.path.exists():
            # the file's first chunk: built in memory, then written beside
            # RUN.h5 and renamed, so that RUN.h5 never exists half created
            # and a full disk fails in a plain write, not inside HDF5
            from planck_bayes._io import write_bytes_atomic

            image = io.BytesIO()
            self._append(h5py.File(image, "w"), chain, log_prob, checkpoint)
            try:
                write_bytes_atomic(self.path, image.getbuffer())
            except OSError as exc:
                raise OSError(exc.errno, f"{exc.strerror}; none of the first {len(chain)} steps "
                              "is kept: make room and rerun", str(self.path)) from None
            return
        from planck_bayes._io import reserve

        try:  # room for all HDF5 will write, or nothing is written
            reserve(self.path, self._growth(chain, checkpoint))
        except OSError as exc:
            raise OSError(exc.errno, f"{exc.strerror}; the chain is kept at its last commit "
                          f"(step {checkpoint.steps - len(chain)}): make room and rerun to "
                          "resume", str(self.path)) from None
        # HDF5 cuts the file back to its end of data when it closes
        self._append(h5py.File(self.path, "a"), chain, log_prob, checkpoint)

    def _growth(self, chain, checkpoint) -> int:
        """An upper bound of what an append of ``chain`` adds to the file:
        its rows' new HDF5 chunks (chain and log_prob), the new checks' and
        the checksum table's, and room for the chunk indexes' nodes."""
        import h5py

        n_new, nwalkers, ndim = chain.shape
        with h5py.File(self.path, "r") as f:
            g = f[self.group]
            slot = int(g.attrs["planck_bayes_commit"])
            done, checks, chunks = ((0, 0, 0) if slot < 0 else
                                    (int(v) for v in g["resume_scalars"][slot, [0, 1, 6]]))
            rows = g["chain"].chunks[0]
        fresh = -(-(done + n_new) // rows) - done // rows
        new_checks = max(len(checkpoint.history) - checks, 0)
        small = 64 * (ndim * 8 + 8) + 64 * (8 + 4)  # a chunk of each table of 64 rows
        return (fresh * rows * nwalkers * (ndim + 1) * 8
                + (1 + new_checks // 64) * small + (1 + chunks // 64) * small + (64 << 10))

    def _append(self, handle, chain, log_prob, checkpoint) -> None:
        n_new, nwalkers, ndim = chain.shape
        with handle as f:
            g = f[self.group] if self.group in f else self._create(f, nwalkers, ndim)
            slot = int(g.attrs["planck_bayes_commit"])
            done, checks, chunks = ((0, 0, 0) if slot < 0 else
                                    (int(v) for v in g["resume_scalars"][slot, [0, 1, 6]]))
            if done + n_new != checkpoint.steps:
                raise RuntimeError(f"append of {n_new} rows to {done} committed, "
                                   f"but the checkpoint counts {checkpoint.steps}")
            # 1. the rows beyond the commit (cutting off any leftover of a
            # kill), their checksum, the new checks
            for name, rows in (("chain", chain), ("log_prob", log_prob)):
                g[name].resize(done + n_new, axis=0)
                g[name][done:] = rows
            for name in ("chunk_ends", "chunk_crc32"):
                g[name].resize(chunks + 1, axis=0)
            g["chunk_ends"][chunks] = checkpoint.steps
            g["chunk_crc32"][chunks] = _rows_crc32(chain, log_prob)
            new = checkpoint.history[checks:]
            k = checks + len(new)
            for name in ("tau_history", "tau_history_steps"):
                g[name].resize(k, axis=0)
            if new:
                g["tau_history"][checks:] = np.array([t for _, t in new], dtype=float)
                g["tau_history_steps"][checks:] = np.array([s for s, _ in new], dtype=np.int64)
            # 2. the state, in the slot not in use, with its checksum
            slot = 1 if slot == 0 else 0
            name, keys, pos, has_gauss, cached = checkpoint.random_state
            keys = np.asarray(keys, dtype=np.uint32)
            accepted = np.asarray(checkpoint.accepted, dtype=float)
            scalars = np.array([checkpoint.steps, k, checkpoint.converged, pos, has_gauss, cached,
                                chunks + 1], dtype=float)
            g["resume_random_keys"][slot] = keys
            g["resume_accepted"][slot] = accepted
            g["resume_scalars"][slot] = scalars
            g["resume_crc32"][slot] = _state_crc32(
                scalars, keys, accepted, g["tau_history"][:k], g["tau_history_steps"][:k],
                g["chunk_ends"][:chunks + 1], g["chunk_crc32"][:chunks + 1])
            f.flush()
            # 3. the commit: one integer, in place
            g.attrs.modify("planck_bayes_commit", np.int64(slot))
            f.flush()
            # 4. emcee's mirror (in place too: no space lost per append)
            g["accepted"][:] = checkpoint.accepted
            g.attrs.modify("random_state_1", keys)
            g.attrs.modify("random_state_2", np.int64(pos))
            g.attrs.modify("random_state_3", np.int64(has_gauss))
            g.attrs.modify("random_state_4", np.float64(cached))
            g.attrs.modify("iteration", np.int64(checkpoint.steps))

    def _create(self, f, nwalkers, ndim):
        import emcee

        row = nwalkers * ndim * 8
        rows = int(max(1, min(self._bound.get("check_every", 250), _MAX_CHUNK_BYTES // row)))
        g = f.create_group(self.group)
        g.attrs["planck_bayes_layout"] = LAYOUT
        g.attrs["planck_bayes_identity"] = json.dumps(self._bound, sort_keys=True)
        g.attrs["planck_bayes_commit"] = np.int64(-1)
        g.attrs["version"] = emcee.__version__
        g.attrs["nwalkers"] = nwalkers
        g.attrs["ndim"] = ndim
        g.attrs["has_blobs"] = False
        g.attrs["iteration"] = np.int64(0)
        g.attrs["random_state_0"] = "MT19937"
        g.attrs["random_state_1"] = np.zeros(624, dtype=np.uint32)
        g.attrs["random_state_2"] = np.int64(0)
        g.attrs["random_state_3"] = np.int64(0)
        g.attrs["random_state_4"] = np.float64(0)
        g.create_dataset("accepted", data=np.zeros(nwalkers))
        g.create_dataset("chain", (0, nwalkers, ndim), maxshape=(None, nwalkers, ndim),
                         dtype="f8", chunks=(rows, nwalkers, ndim))
        g.create_dataset("log_prob", (0, nwalkers), maxshape=(None, nwalkers), dtype="f8",
                         chunks=(rows, nwalkers))
        g.create_dataset("tau_history", (0, ndim), maxshape=(None, ndim), dtype="f8",
                         chunks=(64, ndim))
        g.create_dataset("tau_history_steps", (0,), maxshape=(None,), dtype="i8", chunks=(64,))
        g.create_dataset("chunk_ends", (0,), maxshape=(None,), dtype="i8", chunks=(64,))
        g.create_dataset("chunk_crc32", (0,), maxshape=(None,), dtype="u4", chunks=(64,))
        g.create_dataset("resume_random_keys", data=np.zeros((2, 624), dtype=np.uint32))
        g.create_dataset("resume_accepted", data=np.zeros((2, nwalkers)))
        g.create_dataset("resume_scalars", data=np.zeros((2, 7)))
        g.create_dataset("resume_crc32", data=np.zeros(2, dtype=np.uint32))
        return g
