#!/usr/bin/env bash
# Fails when a git-tracked text file names an absolute path that belongs to one machine (a
# session's working directory, a user's home, a temporary directory of one run), listing each
# hit as FILE:LINE: TEXT. Such a path means nothing on another machine, so configs, scripts,
# docs and recorded data name paths relative to the repository root instead.
#
# Usage: bash deploy/check-paths.sh        (exit status 0: no hit; 1: hits, listed; 2: an error)
#
# The rule. A hit is a "/" that starts a path (the character before it is not a letter, a digit
# or one of _ . ~ $ } / @ % + -, so "build/work/x", "${ROOT}/work", "~/work" and the paths
# inside URLs do not count) followed by one of:
#   /work, /root                  as a whole component: "/work", "/work/...", not "/workspace"
#   /home/NAME, /Users/NAME       a user's home directory
#   /tmp/NAME, /var/tmp/NAME      a literal name under a temporary directory; "/tmp" alone, a
#                                 name made from a variable ("/tmp/$dir") and a mktemp template
#                                 ("/tmp/locus.XXXXXX") do not count
#   /mnt/NAME, /media/NAME, /scratch/NAME   a mount of one machine or cluster
# Paths that every Debian machine has (/usr, /bin, /etc, /dev, /dev/shm, /proc, /sys, /run, /opt,
# /var/lib, ...) do not count. Binary files are skipped (git grep -I), and so are this script
# and its allow-list.
#
# Allow-list: deploy/check-paths.allow, if it exists. Each line that is not empty and does not
# start with "#" is "FILE:TEXT": a hit in FILE (a path from the repository root) whose line
# contains TEXT (a fixed string) is allowed. Use it only for a path that truly has to be
# absolute, and say why in a comment above the line.
set -euo pipefail
cd "$(dirname "$0")/.."

allow_file=deploy/check-paths.allow
pattern='(?<![\w.~$}/@%+-])(?:/(?:work|root)(?![\w.-])|/(?:home|Users|mnt|media|scratch)/[\w.-]+|/(?:var/)?tmp/(?![\w.-]*XXX)[\w.][\w.-]*)'

status=0
# The tracked files of a git checkout; without git (a copy of the tree), every text file but the
# build and run outputs.
if command -v git >/dev/null 2>&1 && git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  hits=$(git grep -I -n -P -e "$pattern" -- . ":(exclude)deploy/check-paths.sh" \
    ":(exclude)$allow_file") || status=$?
else
  hits=$(grep -r -I -n -P -e "$pattern" --exclude-dir=.git --exclude-dir=build --exclude-dir=runs \
    --exclude-dir=__pycache__ --exclude=check-paths.sh --exclude=check-paths.allow . |
    sed 's#^\./##') || status=$?
fi
if [[ $status -gt 1 ]]; then
  echo "check-paths: grep failed (status $status)" >&2
  exit 2
fi

allowed=()
if [[ -f $allow_file ]]; then
  while IFS= read -r entry; do
    [[ -z $entry || $entry == \#* ]] && continue
    if [[ $entry != *:?* ]]; then
      echo "check-paths: $allow_file: not FILE:TEXT: $entry" >&2
      exit 2
    fi
    allowed+=("$entry")
  done <"$allow_file"
fi

count=0
while IFS= read -r hit; do
  [[ -z $hit ]] && continue
  file=${hit%%:*}
  rest=${hit#*:}
  line=${rest%%:*}
  text=${rest#*:}
  ok=0
  for entry in "${allowed[@]+"${allowed[@]}"}"; do
    if [[ $file == "${entry%%:*}" && $text == *"${entry#*:}"* ]]; then
      ok=1
      break
    fi
  done
  ((ok)) && continue
  text=${text#"${text%%[![:space:]]*}"}
  ((${#text} > 160)) && text="${text:0:157}..."
  echo "$file:$line: $text"
  count=$((count + 1))
done <<<"$hits"

if ((count > 0)); then
  echo "check-paths: $count line(s) name a path of one machine (the rule: deploy/check-paths.sh);" \
    "name it relative to the repository root instead" >&2
  exit 1
fi
echo "check-paths: no tracked text file names a path of one machine"
