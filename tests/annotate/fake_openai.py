"""A local OpenAI-compatible chat server (http.server in a thread) with scripted faults."""
from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

GOOD_REPLY = {"said": "I want to call my friend.", "meant": "The user needs a phone.",
              "object": "phone", "goal": "the hand", "summary": "Put the phone in the hand."}


class FakeOpenAI:
    """``faults``: actions consumed one per request ("timeout", "401", "429", "500",
    "malformed", "wrong_schema", "special_token", "huge" (a 2 MB summary), "body_not_json",
    "ok"); once empty every request succeeds. ``latency`` seconds per reply."""

    def __init__(self, faults=(), latency: float = 0.0, timeout_sleep: float = 1.0):
        self.faults = list(faults)
        self.latency, self.timeout_sleep = latency, timeout_sleep
        self.requests: list[dict] = []
        self.lock = threading.Lock()
        self.max_concurrent = self._active = 0
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output clean
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server.lock:
                    server.requests.append(body)
                    fault = server.faults.pop(0) if server.faults else "ok"
                    server._active += 1
                    server.max_concurrent = max(server.max_concurrent, server._active)
                try:
                    self._answer(body, fault)
                except (BrokenPipeError, ConnectionResetError):
                    pass
                finally:
                    with server.lock:
                        server._active -= 1

            def _answer(self, body, fault):
                time.sleep(server.latency)
                if fault == "timeout":
                    time.sleep(server.timeout_sleep)
                if fault in ("401", "429", "500"):
                    return self._send(int(fault), {"error": {"message": f"injected {fault}"}})
                if fault == "body_not_json":  # a proxy's error page with status 200
                    return self._send_raw(200, b"<html>upstream error</html>", "application/json")
                content = {"malformed": '{"said": "unterminated',
                           "wrong_schema": json.dumps({"said": "x", "meant": 3}),
                           "special_token": json.dumps({**GOOD_REPLY, "summary": "Put the <|image_pad|> phone."}),
                           "huge": json.dumps({**GOOD_REPLY, "summary": "Put the phone. " * 140_000}),
                           }.get(fault, json.dumps(GOOD_REPLY))
                self._send(200, {"id": "c1", "object": "chat.completion", "created": 0,
                                 "model": body["model"],
                                 "choices": [{"index": 0, "finish_reason": "stop",
                                              "message": {"role": "assistant", "content": content}}],
                                 "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}})

            def _send(self, code, obj):
                self._send_raw(code, json.dumps(obj).encode(), "application/json")

            def _send_raw(self, code, data, content_type):
                self.send_response(code)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()
