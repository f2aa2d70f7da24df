"""Hostile and damaged MCAP files: every file-reading verb answers in one line (no ROS)."""
import json
import math
import os
from pathlib import Path
import random
import struct
import subprocess
import sys

from gear_ros.cli import main as cli_main
from gear_ros.io import bag_io
from mcap.reader import make_reader
import pytest

JS = 'sensor_msgs/msg/JointState'
PEV = 'rcl_interfaces/msg/ParameterEvent'
T0 = 1_700_000_000_000_000_000
HERE = Path(__file__).resolve().parent
VERBS = ['inspect', 'analyze', 'replay', 'recover', 'to-rerun', 'ros2 bag info']
FAIL_RC = {'ros2 bag info': 1}          # ros2cli: a failed verb exits 1; gear-ros: 2
CHUNK_HEAD = 9 + 8 + 8 + 8 + 4 + 4      # record header .. compression length


def _state(i, sec=None):
    ns = i * 10_000_000
    return {'header': {'stamp': {'sec': ns // 10**9 if sec is None else sec,
                                 'nanosec': ns % 10**9}},
            'name': ['gear_mesh'], 'position': [0.3 + 0.2 * math.sin(0.66 * ns * 1e-9)],
            'velocity': [0.0], 'effort': [0.0]}


def _event(value):
    return {'stamp': {'sec': 0, 'nanosec': 0}, 'node': '/gear_plant', 'new_parameters': [],
            'changed_parameters': [{'name': 'g1', 'value': {'type': 3, 'double_value': value}}],
            'deleted_parameters': []}


def write_run(path, n=700, chunks=7, stray=None, state_type=JS, compression='none'):
    """Write a gear_ros-like run of ``n`` steps in ``chunks`` chunks; return the path."""
    with bag_io.Ros2McapWriter(path, chunk_seconds=n * 0.01 / chunks * 1.0001,
                               compression=compression) as w:
        w.add_topic('/gear/state', state_type)
        w.add_topic('/gear/feedback_force', JS)
        w.add_topic('/parameter_events', PEV)
        for i in range(n):
            t = T0 + i * 10_000_000
            if state_type == JS:
                w.write('/gear/state', _state(i, stray if i == n // 2 else None), t)
            else:
                w.write('/gear/state', {'data': float(i)}, t)
            w.write('/gear/feedback_force', _state(i), t)
            if i in (1, n // 2):
                w.write('/parameter_events', _event(0.1 * i), t)
    return path


def chunks_of(path):
    """Return ``[(offset, records_start, records_end, messages)]`` of each chunk, file order."""
    data = Path(path).read_bytes()
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    out = []
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        o = index.chunk_start_offset
        (clen,) = struct.unpack_from('<I', data, o + CHUNK_HEAD - 4)
        (rlen,) = struct.unpack_from('<Q', data, o + CHUNK_HEAD + clen)
        start = o + CHUNK_HEAD + clen + 8
        pos, count = start, 0
        while pos < start + rlen:
            op, ln = struct.unpack_from('<BQ', data, pos)
            count += op == 0x05
            pos += 9 + ln
        out.append((o, start, start + rlen, count))
    return out


def flipped(src, dst, pos, bit=4):
    data = bytearray(Path(src).read_bytes())
    data[pos] ^= 1 << bit
    Path(dst).write_bytes(bytes(data))
    return dst


@pytest.fixture(scope='module')
def run_file(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp('fuzz') / 'run.mcap')


def _verb(verb, path, tmp):
    """Run one verb in a worker process (bounded by a timeout); return its result dict."""
    return _verb_cases(verb, [('one', str(path))], tmp, timeout=60)['one']


def _verb_cases(verb, cases, tmp, timeout=180):
    spec = Path(tmp) / f'spec_{verb.replace(" ", "_")}.json'
    out = str(spec) + '.out'
    spec.write_text(json.dumps({'verb': verb, 'cases': cases, 'tmp': str(tmp), 'out': out}))
    env = dict(os.environ, RERUN_LOG_TIME='0', MPLBACKEND='Agg')
    try:
        subprocess.run([sys.executable, str(HERE / 'fuzz_worker.py'), str(spec)], env=env,
                       timeout=timeout, check=True, cwd=tmp)
    except subprocess.TimeoutExpired:
        current = Path(out + '.current').read_text()
        pytest.fail(f'{verb} hung (over {timeout} s) on case {current}')
    return json.loads(Path(out).read_text())


def _one_line_error(verb, res):
    err = res['stderr'].strip()
    assert not res['traceback'], res['traceback']
    assert 'Traceback' not in err, err
    assert res['rc'] == FAIL_RC.get(verb, 2), res
    assert len(err.splitlines()) == 1, err
    return err


# --- corrupt chunks ---------------------------------------------------------------------------

@pytest.mark.parametrize('verb', ['inspect', 'analyze', 'replay', 'to-rerun', 'ros2 bag info'])
def test_corrupt_chunk_is_an_error_naming_it(run_file, tmp_path, verb):
    offset, start, end, _ = chunks_of(run_file)[1]
    bad = flipped(run_file, tmp_path / 'bad.mcap', (start + end) // 2)
    err = _one_line_error(verb, _verb(verb, bad, tmp_path))
    assert f'chunk 1 (at byte {offset}): CRC mismatch' in err and str(bad) in err, err


def test_recover_skips_a_corrupt_chunk_and_keeps_the_others(tmp_path, capsys):
    src = write_run(tmp_path / 'big.mcap', n=12621)           # 25,244 messages in 7 chunks
    chunks = chunks_of(src)
    total = sum(c[3] for c in chunks)
    assert len(chunks) == 7 and total == 25244 == bag_io.describe(src).message_count
    for k in (0, 1, 6):          # chunk 0 also holds the channel and schema records
        offset, start, end, count = chunks[k]
        bad = flipped(src, tmp_path / f'bad{k}.mcap', start + 100)
        fixed = tmp_path / f'fixed{k}.mcap'
        assert cli_main(['recover', str(bad), str(fixed)]) == 0
        out = capsys.readouterr().out
        assert f'{total - count} messages from 6 complete chunks' in out, out
        assert f'skipped chunk {k} at bytes {offset}..' in out and 'CRC mismatch' in out
        summary = bag_io.describe(fixed)
        assert summary.message_count == total - count
        assert summary.topic('/gear/state').count == summary.topic('/gear/feedback_force').count
    # a flipped bit in a chunk's own length field: reading resumes at the next chunk
    offset, _, _, count = chunks[2]
    bad = flipped(src, tmp_path / 'len.mcap', offset + 6, bit=0)
    report = bag_io.recover(bad, tmp_path / 'len_fixed.mcap')
    assert report.messages_kept == total - count and report.chunks_kept == 6
    assert [(s['chunk'], s['offset'], s['end']) for s in report.skipped] == [
        (2, offset, chunks[3][0])]


def test_chunk_crc_is_what_catches_a_payload_flip(run_file, tmp_path):
    """The bytes a payload flip changes still frame and decode: only the CRC finds them."""
    offset, start, end, _ = chunks_of(run_file)[3]
    data = bytearray(run_file.read_bytes())
    # the velocity value of a JointState in the middle of the chunk: any bit decodes
    pos = data.index(struct.pack('<d', 0.0), (start + end) // 2)
    bad = tmp_path / 'payload.mcap'
    data[pos + 7] ^= 0x40
    bad.write_bytes(bytes(data))
    with pytest.raises(bag_io.BagError, match=f'chunk 3 \\(at byte {offset}\\): CRC mismatch'):
        bag_io.verify(bad)
    with pytest.raises(bag_io.CorruptChunk, match='CRC mismatch'):
        with open(bad, 'rb') as f:
            f.seek(offset + 9)
            length = struct.unpack_from('<Q', data, offset + 1)[0]
            bag_io.chunk_records(bag_io._read_chunk(f.read(length)))


def test_rerun_gets_no_chunk_with_bad_inner_lengths(run_file, tmp_path):
    """A chunk whose CRC matches but whose first record is 2**40 bytes long hung Rerun."""
    offset, start, end, _ = chunks_of(run_file)[1]
    data = bytearray(run_file.read_bytes())
    struct.pack_into('<Q', data, start + 1, struct.unpack_from('<Q', data, start + 1)[0] + 2**40)
    import zlib
    struct.pack_into('<I', data, offset + 9 + 24, zlib.crc32(bytes(data[start:end])))
    bad = tmp_path / 'inner.mcap'
    bad.write_bytes(bytes(data))
    err = _one_line_error('to-rerun', _verb('to-rerun', bad, tmp_path))
    assert f'chunk 1 (at byte {offset}): inner' in err or 'longer than its chunk' in err, err


def test_ros2_bag_info_checks_the_files_of_a_bag_folder(run_file, tmp_path):
    from gear_ros.ros2cli import bag
    folder = tmp_path / 'run'
    folder.mkdir()
    good = folder / 'run_0.mcap'
    good.write_bytes(run_file.read_bytes())
    bag.write_metadata(str(folder), str(good))
    assert _verb('ros2 bag info', folder, tmp_path)['rc'] == 0
    offset, start, end, _ = chunks_of(good)[2]
    flipped(run_file, good, start + 10)
    err = _one_line_error('ros2 bag info', _verb('ros2 bag info', folder, tmp_path))
    assert err.startswith('[ERROR] [ros2bag]: ') and f'chunk 2 (at byte {offset})' in err, err


def test_undecodable_message_with_a_good_crc_is_one_line(tmp_path):
    """A JointState whose name count says 2**31 - 1: CRC fine, the decoders must say no."""
    path = tmp_path / 'cdr.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/gear/state', JS)
        raw = bytearray(w.encode(JS, _state(1)))
        struct.pack_into('<I', raw, raw.index(struct.pack('<I', 1), 16), 2**31 - 1)
        for i in range(20):
            w.write('/gear/state', _state(i), T0 + i)
        w.write('/gear/state', bytes(raw), T0 + 20)
    for verb in ('analyze', 'to-rerun'):
        err = _one_line_error(verb, _verb(verb, path, tmp_path))
        assert 'decoded 20 of 21' in err or 'corrupt MCAP' in err, err


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_compressed_chunks_are_checked_too(tmp_path, compression):
    src = write_run(tmp_path / 'c.mcap', n=300, chunks=3, compression=compression)
    assert bag_io.describe(src).message_count == 602
    offset, start, end, _ = chunks_of(src)[1]
    for k, pos in enumerate(range(start, end, max((end - start) // 7, 1))):
        bad = flipped(src, tmp_path / f'c{k}.mcap', pos, bit=k % 8)
        with pytest.raises(bag_io.BagError, match=f'chunk 1 \\(at byte {offset}\\): ') as err:
            bag_io.describe(bad)
        assert '\n' not in str(err.value)
        report = bag_io.recover(bad, tmp_path / f'r{k}.mcap')
        assert [s['chunk'] for s in report.skipped] == [1] and report.chunks_kept == 2


def test_fields_outside_the_crc_are_checked(run_file, tmp_path):
    """A chunk's time range and its message indexes are not CRC-covered: checked against it."""
    offset, start, end, _ = chunks_of(run_file)[2]
    cases = {offset + 9 + 3: 'its time range',                  # message_start_time
             end + 9 + 2 + 4 + 16 + 2: 'message index time',    # second entry's log time
             end + 9 + 2 + 4 + 16 + 8 + 1: 'message index points',  # second entry's offset
             end + 9: 'message index channel'}                  # channel id
    for k, (pos, text) in enumerate(cases.items()):
        bad = flipped(run_file, tmp_path / f'f{k}.mcap', pos, bit=1)
        with pytest.raises(bag_io.BagError, match=f'chunk 2 \\(at byte {offset}\\): .*{text}'):
            bag_io.describe(bad)


def test_data_section_crc_is_checked_when_stored(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / 'dcrc.mcap'
    with open(path, 'wb') as f:
        w = Writer(f, enable_data_crcs=True)
        w.start(profile='ros2', library='the header is outside every chunk')
        w.finish()
    assert bag_io.describe(path).message_count == 0
    data = path.read_bytes()
    bad = flipped(path, tmp_path / 'bad.mcap', data.index(b'outside'))
    with pytest.raises(bag_io.BagError, match='data section CRC mismatch'):
        bag_io.describe(bad)


def test_sizes_beyond_the_file_or_the_cap_are_one_line_errors(tmp_path, monkeypatch, capsys):
    src = write_run(tmp_path / 'z.mcap', n=200, chunks=2, compression='zstd')
    assert bag_io.describe(src).message_count == 402
    monkeypatch.setattr(bag_io, 'MAX_CHUNK_BYTES', 1000)
    bag_io._VERIFIED.clear()
    with pytest.raises(SystemExit):
        cli_main(['inspect', str(src)])
    err = capsys.readouterr().err
    assert 'chunk 0 (at byte' in err and 'exceeds the limit of 1000 bytes' in err, err
    monkeypatch.undo()
    bag_io._VERIFIED.clear()
    offset = chunks_of(src)[0][0]
    huge = flipped(src, tmp_path / 'huge.mcap', offset + 7, bit=3)     # length + 2**51
    with pytest.raises(bag_io.BagError, match=r'length \d+ runs \d+ bytes past the end'):
        bag_io.describe(huge)


# --- analyze ----------------------------------------------------------------------------------

def test_analyze_skips_a_stray_stamp(tmp_path, capsys):
    path = write_run(tmp_path / 'stray.mcap', n=2000, stray=2**31 - 1)
    assert cli_main(['analyze', '--json', str(path)]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result['stray_samples'] == 1 and result['samples'] == 1999
    assert result['t_end'] < 20.0 and len(result['windows']) <= 1
    assert captured.err.count('\n') == 1 and 'skipped 1 /gear/state samples' in captured.err


def test_analyze_window_count_is_bounded(tmp_path, capsys):
    path = tmp_path / 'two.mcap'
    with bag_io.Ros2McapWriter(path) as w:       # two samples 2**31 s apart: no stray to tell
        w.add_topic('/gear/state', JS)
        w.write('/gear/state', _state(0, 0), T0)
        w.write('/gear/state', _state(0, 2**31 - 1), T0 + 1)
    with pytest.raises(SystemExit) as exc:
        cli_main(['analyze', str(path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count('\n') == 1
    assert 'windows of 3 forcing periods (limit 1000000)' in err, err


def test_analyze_state_of_another_type(tmp_path, capsys):
    path = write_run(tmp_path / 'f64.mcap', n=50, state_type='std_msgs/msg/Float64')
    with pytest.raises(SystemExit) as exc:
        cli_main(['analyze', str(path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count('\n') == 1
    assert 'has type std_msgs/msg/Float64, expected sensor_msgs/msg/JointState' in err


# --- output paths -----------------------------------------------------------------------------

@pytest.mark.parametrize('verb', ['recover', 'to-rerun'])
def test_unwritable_outputs_are_one_line_errors(run_file, tmp_path, capsys, verb):
    ext = '.mcap' if verb == 'recover' else '.rrd'
    full = tmp_path / f'full{ext}'
    (tmp_path / f'full{ext}.recovering' if verb == 'recover' else full).symlink_to('/dev/full')
    cases = {f'/sys/x{ext}': 'Permission denied',                 # read-only even for root
             str(tmp_path / ('a' * 300 + ext)): 'File name too long',
             str(full): 'No space left on device'}
    for out, text in cases.items():
        argv = [verb, str(run_file)] + ([out] if verb == 'recover' else ['-o', out])
        with pytest.raises(SystemExit) as exc:
            cli_main(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count('\n') == 1 and text in err, err
        assert 'Traceback' not in err
    assert not any(p.name.startswith('a' * 10) for p in tmp_path.iterdir())
    assert (tmp_path / f'full{ext}').is_symlink() or verb == 'recover'


# --- the fuzz test ----------------------------------------------------------------------------

def mutants(src, tmp, seed=11):
    """
    Write truncated and bit-flipped copies of ``src``; return ``[(name, path, flag)]``.

    ``flag``: ``'records'`` for a flip in a chunk's CRC-covered records, ``'chunk'`` for one in
    a chunk's other fields or its message indexes (every reader must notice both), else False.
    """
    data = src.read_bytes()
    chunks = chunks_of(src)
    rng = random.Random(seed)
    out = []

    def add(name, blob, flag=False):
        path = tmp / f'{name}.mcap'
        path.write_bytes(blob)
        out.append((name, str(path), flag))

    for cut in sorted(rng.sample(range(1, len(data)), 6)) + [len(data) - 1, len(data) - 30]:
        add(f'cut{cut}', data[:cut])
    positions = []
    for offset, start, end, _ in chunks[:3]:
        positions += [(offset + rng.randrange(start - offset), 'chunk'),   # chunk fields
                      (start + rng.randrange(12), 'records'),              # first record head
                      (rng.randrange(start, end), 'records'),              # anywhere inside
                      (rng.randrange(end, end + 40), 'chunk')]             # message indexes
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    positions += [(rng.randrange(summary_start, len(data)), False) for _ in range(5)]
    positions += [(rng.randrange(len(data)), None) for _ in range(5)]
    for pos, flag in positions:
        bit = rng.randrange(8)
        if flag is None:
            flag = any(start <= pos < end for _, start, end, _ in chunks) and 'records'
        blob = bytearray(data)
        blob[pos] ^= 1 << bit
        add(f'flip{pos}.{bit}', bytes(blob), flag)
    return out


@pytest.fixture(scope='module')
def fuzz_cases(run_file):
    tmp = run_file.parent / 'mutants'
    tmp.mkdir()
    return mutants(run_file, tmp)


@pytest.mark.parametrize('verb', VERBS)
def test_fuzz_every_file_reader(fuzz_cases, tmp_path, verb):
    assert len(fuzz_cases) == 30
    results = _verb_cases(verb, [(name, path) for name, path, _ in fuzz_cases], tmp_path)
    must_fail = {name for name, _, flag in fuzz_cases if flag}
    in_records = {name for name, _, flag in fuzz_cases if flag == 'records'}
    ok = 0
    for name, res in results.items():
        err = res['stderr'].strip()
        where = f'{verb} on {name}: {res}'
        assert not res['traceback'], where
        assert 'Traceback' not in err and len(err.splitlines()) <= 1, where
        if res['rc'] == 0:
            ok += 1
            assert not err or ': warning: ' in err, where
        else:
            assert res['rc'] == FAIL_RC.get(verb, 2) and err, where
        if name in must_fail:     # a chunk or its message indexes changed: always noticed
            if verb != 'recover':
                assert res['rc'] != 0 and 'chunk ' in err, where
        if name in in_records and verb == 'recover':     # a CRC-covered byte: chunk skipped
            assert 'skipped chunk' in res['stdout'], where
    assert ok < len(results) or verb == 'recover'    # recover repairs what it can
