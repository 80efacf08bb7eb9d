#!/usr/bin/env python3
"""Resident memory of tessera-serve under two kinds of pressure (figures for the memory limits):
many connections each holding an unfinished request body of just under 1 MiB, then many API
requests with random bearer tokens of 12-15 KB. Starts its own server on an empty tileset folder.

usage: server_memory.py TESSERA_SERVE [--connections N] [--tokens N] [server options ...]
"""
import argparse, os, random, resource, socket, string, subprocess, sys, tempfile, time


def rss_mb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("server")
    ap.add_argument("--connections", type=int, default=1500)
    ap.add_argument("--tokens", type=int, default=20000)
    args, extra = ap.parse_known_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    work = tempfile.mkdtemp(prefix="tessera-memory-")
    os.makedirs(f"{work}/tilesets/site")
    with open(f"{work}/tilesets/site/tileset.json", "w") as f:
        f.write('{"asset": {"version": "1.1"}, "geometricError": 1, "root": {}}')
    server = subprocess.Popen([args.server, "--quiet", "--tilesets", f"{work}/tilesets", "--db", f"{work}/atlas.db",
                               "--port", "0", "--rate-read", "1000"] + extra, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    port = int(server.stdout.readline().decode().rsplit(":", 1)[1].strip("/\n"))
    print(f"idle: {rss_mb(server.pid):.0f} MB")

    body = 1024 * 1024 - 1024
    head = (f"POST /api/tilesets/site/annotations HTTP/1.1\r\nHost: x\r\nContent-Length: {body}\r\n\r\n").encode()
    chunk = b" " * (body - 1)  # one byte short: the request stays unfinished
    held, left = [], {}
    for _ in range(args.connections):
        try:
            s = socket.create_connection(("127.0.0.1", port))
            s.setblocking(False)
            s.send(head)
            held.append(s)
            left[s] = 0
        except OSError:
            pass
    # Round robin until every body is sent but its last byte (or the server stopped taking it).
    deadline = time.time() + 60
    while left and time.time() < deadline:
        for s, sent in list(left.items()):
            try:
                n = s.send(chunk[sent:sent + 262144])
                left[s] = sent + n
                if left[s] >= len(chunk):
                    del left[s]
            except BlockingIOError:
                pass
            except OSError:
                del left[s]
                held.remove(s)
    time.sleep(5)  # the server reads what the kernel holds for it
    print(f"{len(held)} connections, {len(held) - len(left)} of them holding a {body}-byte body: {rss_mb(server.pid):.0f} MB")
    for s in held:
        s.close()
    time.sleep(2)
    print(f"after they closed: {rss_mb(server.pid):.0f} MB")

    conn = socket.create_connection(("127.0.0.1", port))
    rng = random.Random(1)
    for i in range(args.tokens):
        token = "".join(rng.choices(string.ascii_letters, k=rng.randint(12000, 15000)))
        req = f"GET /api/tilesets/site/annotations HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n\r\n".encode()
        conn.sendall(req)
        reply = b""
        while b"\r\n\r\n" not in reply:
            reply += conn.recv(65536)
        length = int(reply.split(b"Content-Length: ", 1)[1].split(b"\r\n", 1)[0])
        while len(reply.split(b"\r\n\r\n", 1)[1]) < length:
            reply += conn.recv(65536)
    print(f"after {args.tokens} requests with random 12-15 KB tokens: {rss_mb(server.pid):.0f} MB")
    server.terminate()
    server.wait()
    subprocess.run(["rm", "-rf", work])


if __name__ == "__main__":
    sys.exit(main())
