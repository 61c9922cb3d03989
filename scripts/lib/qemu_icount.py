"""Guest instructions a program retires under qemu-user, without QEMU's plugins (Debian ships
none): QEMU logs every translated block's instructions (`-d in_asm`) and, with chaining off,
every block it executes (`-d exec,nochain`); the count is the sum over executed blocks of
their length. Streams the log, so hundreds of millions of instructions need no disk.

    python3 qemu_icount.py QEMU [QEMU-ARGS…] -- PROGRAM [ARGS…]

prints `{"instructions": N, "blocks": M, "fmla": F}` as JSON (F: vector fused multiply-adds
retired, the instruction the latency estimate is built on); the program's stdout is passed
through to stderr. Exit status: the program's.
"""
import json
import re
import subprocess
import sys

IN_LINE = re.compile(r"^0x([0-9a-f]+):\s+[0-9a-f]{8}\s+(\S+)")
TRACE = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")


def count(cmd):
    p = subprocess.Popen(cmd, stdout=sys.stderr, stderr=subprocess.PIPE, text=True, bufsize=1 << 20)
    length = {}  # block start pc -> (guest instructions, vector FMLAs)
    block_pc, block_len, block_fmla = None, 0, 0
    executed = blocks = fmla = 0
    for line in p.stderr:
        if line.startswith("Trace "):
            m = TRACE.match(line)
            if m:
                n, f = length.get(int(m.group(1), 16), (0, 0))
                executed += n
                fmla += f
                blocks += 1
            continue
        m = IN_LINE.match(line)
        if m:
            if block_pc is None:
                block_pc = int(m.group(1), 16)
            block_len += 1
            # `fmla v0.4s, …` (vector); the scalar form names s/d registers
            block_fmla += m.group(2) == "fmla" and ".4s" in line
        elif block_pc is not None and not line.strip():
            length[block_pc] = (block_len, block_fmla)
            block_pc, block_len, block_fmla = None, 0, 0
    if block_pc is not None:
        length[block_pc] = (block_len, block_fmla)
    rc = p.wait()
    return rc, executed, blocks, fmla


def main(argv):
    if "--" not in argv:
        sys.exit(__doc__)
    i = argv.index("--")
    qemu, prog = argv[:i], argv[i + 1 :]
    rc, n, b, f = count(qemu + ["-d", "in_asm,exec,nochain"] + prog)
    print(json.dumps({"instructions": n, "blocks": b, "fmla": f}))
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
