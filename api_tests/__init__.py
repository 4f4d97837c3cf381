"""Black-box tests of the HTTP, SSE and WebSocket API (and of the page in a browser)."""
