#!/usr/bin/env bash
# The throwaway PostgreSQL server of the *_pg tests (a ctest fixture runs it before and after them).
#   pg_test_server.sh start STATE_DIR   initdb in a fresh /tmp folder, start on 127.0.0.1 and a free
#                                       port, write the server's URI to STATE_DIR/url
#   pg_test_server.sh stop STATE_DIR    stop it and remove its folder
# Password authentication with a random password; fsync off (the tests kill tessera-serve, never
# PostgreSQL). As root it runs the server as the postgres user, since PostgreSQL refuses root.
set -euo pipefail
cmd=${1:?usage: pg_test_server.sh start|stop STATE_DIR}
state=${2:?usage: pg_test_server.sh start|stop STATE_DIR}

bindir=""
for d in "$(pg_config --bindir 2>/dev/null || true)" $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -rV); do
  if [ -n "$d" ] && [ -x "$d/initdb" ] && [ -x "$d/pg_ctl" ]; then bindir=$d; break; fi
done
if [ -z "$bindir" ]; then
  echo "pg_test_server: PostgreSQL's server programs (initdb, pg_ctl) are not installed, so the *_pg tests cannot run." >&2
  echo "pg_test_server: install them (Debian: apt-get install postgresql libpq-dev) or configure with -DTESSERA_POSTGRESQL_TESTS=OFF." >&2
  exit 1
fi

as_server_user() {
  if [ "$(id -u)" -eq 0 ]; then
    if ! id postgres >/dev/null 2>&1; then
      echo "pg_test_server: running as root needs the postgres user (Debian's postgresql package creates it)" >&2
      exit 1
    fi
    runuser -u postgres -- "$@"
  else
    "$@"
  fi
}

stop() {
  [ -f "$state/datadir" ] || return 0
  local data
  data=$(cat "$state/datadir")
  if [ -f "$data/db/postmaster.pid" ]; then as_server_user "$bindir/pg_ctl" -D "$data/db" -m immediate -w stop >/dev/null || true; fi
  rm -rf "$data" "$state/url" "$state/datadir"
}

case $cmd in
  stop) stop ;;
  start)
    stop  # what an interrupted run left behind
    mkdir -p "$state"
    data=$(mktemp -d /tmp/tessera-pg-XXXXXX)
    echo "$data" >"$state/datadir"
    password=$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')
    (umask 077 && echo "$password" >"$data/pwfile")
    [ "$(id -u)" -ne 0 ] || chown -R postgres "$data"
    as_server_user "$bindir/initdb" -D "$data/db" -U tessera --pwfile="$data/pwfile" -A scram-sha-256 -E UTF8 \
      --locale=C --no-sync >"$data/initdb.log" 2>&1 || { cat "$data/initdb.log" >&2; exit 1; }
    rm -f "$data/pwfile"
    cat >>"$data/db/postgresql.conf" <<CONF
listen_addresses = '127.0.0.1'
unix_socket_directories = ''
fsync = off
max_connections = 400
CONF
    for attempt in $(seq 1 20); do
      port=$((20000 + RANDOM % 40000))
      if as_server_user "$bindir/pg_ctl" -D "$data/db" -l "$data/server.log" -o "-p $port" -w -t 60 start >/dev/null; then
        (umask 077 && echo "postgresql://tessera:$password@127.0.0.1:$port/" >"$state/url")
        echo "pg_test_server: PostgreSQL $("$bindir/postgres" -V | awk '{print $3}') on 127.0.0.1:$port, data in $data"
        exit 0
      fi
      grep -q "could not bind\|Address already in use" "$data/server.log" 2>/dev/null || { cat "$data/server.log" >&2; exit 1; }
    done
    echo "pg_test_server: no free port found after 20 attempts" >&2
    exit 1 ;;
  *) echo "usage: pg_test_server.sh start|stop STATE_DIR" >&2; exit 2 ;;
esac
