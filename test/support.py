"""Small helpers shared by the node and recording tests."""
import struct
import time


def wait_until(cond, timeout=60.0, poll=0.01):
    """Poll ``cond`` every ``poll`` s; return True once it holds, False after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(poll)
    return True


def complete_chunk_messages(data):
    """Count the MCAP messages in ``data`` whose chunk lies whole in it (an mcap-free oracle)."""
    pos, count = 8, 0
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        if opcode == 0x06:                                    # Chunk
            body = pos + 9 + 8 + 8 + 8 + 4
            (clen,) = struct.unpack_from('<I', data, body)
            body += 4 + clen
            (rlen,) = struct.unpack_from('<Q', data, body)
            rpos, rend = body + 8, body + 8 + rlen
            while rpos < rend:
                op, ln = struct.unpack_from('<BQ', data, rpos)
                count += op == 0x05                           # Message
                rpos += 9 + ln
        elif opcode == 0x05:
            count += 1
        pos = end
    return count
