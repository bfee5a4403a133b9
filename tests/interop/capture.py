"""Captures every UDP datagram on an interface (an AF_PACKET socket: root, inside the test's
network namespace) for a while, and writes their payloads to a file, each as a 4-byte
big-endian length then the bytes — what went on the wire, to look for plain text in.

    python capture.py OUT --seconds 20 [--interface lo]

Prints one JSON object: how many datagrams and bytes were captured."""

import argparse
import json
import socket
import struct
import time

ETH_P_ALL = 0x0003


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--interface", default="lo")
    args = parser.parse_args()
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    # Room for bursts (a raw camera's frame is a few 64 kB datagrams at once); root may
    # exceed rmem_max.
    sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 32 << 20)
    sock.bind((args.interface, 0))
    sock.settimeout(0.2)
    end = time.monotonic() + args.seconds
    datagrams = size = 0
    with open(args.out, "wb") as out:
        print(json.dumps({"ready": True}), flush=True)
        while time.monotonic() < end:
            try:
                frame, (_, _, packet_type, _, _) = sock.recvfrom(1 << 17)
            except socket.timeout:
                continue
            # Loopback delivers each packet twice (outgoing and incoming): keep one.
            if packet_type == socket.PACKET_OUTGOING:
                continue
            # Ethernet (14 bytes, all zero on lo) + IPv4 + UDP.
            ip = frame[14:]
            if len(ip) < 20 or ip[0] >> 4 != 4 or ip[9] != socket.IPPROTO_UDP:
                continue
            header = (ip[0] & 0x0F) * 4
            payload = ip[header + 8:]
            out.write(struct.pack(">I", len(payload)) + payload)
            datagrams += 1
            size += len(payload)
    print(json.dumps({"datagrams": datagrams, "bytes": size}), flush=True)


if __name__ == "__main__":
    main()
