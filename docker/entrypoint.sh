#!/bin/bash
# The image's two processes: apu-servo on 127.0.0.1:8001 (its own limits, server/serving.py) and
# nginx on 0.0.0.0:8000 in front of it (docker/nginx.conf: the same limits at the network edge).
# When either ends the other is stopped and the container ends with its status, so that Docker's
# restart policy sees the failure.
set -u
apu-servo serve --host 127.0.0.1 --port 8001 &
app=$!
nginx -e /dev/stderr -c /app/docker/nginx.conf -g 'daemon off;' &
proxy=$!
trap 'kill -TERM "$app" "$proxy" 2>/dev/null' TERM INT
wait -n "$app" "$proxy"
status=$?
kill -TERM "$app" "$proxy" 2>/dev/null
wait
exit "$status"
