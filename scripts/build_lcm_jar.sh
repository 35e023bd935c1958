#!/usr/bin/env bash
# The Java classes of the LCM package dsm (lcm_types/*.lcm) in one jar, so that lcm-spy (and any Java LCM
# program) decodes dsm.* messages: lcm-gen -j, javac against the lcm.jar of the pip lcm wheel, jar.
# Usage: scripts/build_lcm_jar.sh [OUT_JAR]   (default build/lcm-java/dsm_lcmtypes.jar)
# Needs a JDK (javac, jar; Debian: default-jdk-headless, which scripts/setup.sh installs). Prints the jar's
# path; use it as CLASSPATH=OUT_JAR lcm-spy (README, "LCM tools").
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-build/lcm-java/dsm_lcmtypes.jar}"
py="${PYTHON:-.venv/bin/python}"
lcm_gen="$(dirname "$py")/lcm-gen"
for tool in javac jar; do
  command -v "$tool" >/dev/null || { echo "build_lcm_jar.sh: $tool not found (a JDK: apt-get install default-jdk-headless)" >&2; exit 1; }
done
[[ -x "$lcm_gen" ]] || { echo "build_lcm_jar.sh: $lcm_gen not found (the pip lcm wheel)" >&2; exit 1; }
lcm_jar="$("$py" -c 'import lcm, pathlib; print(pathlib.Path(lcm.__file__).resolve().parent.parent / "share/java/lcm.jar")')"
[[ -f "$lcm_jar" ]] || { echo "build_lcm_jar.sh: $lcm_jar not found (the pip lcm wheel ships it)" >&2; exit 1; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$lcm_gen" -j --jpath "$tmp/src" lcm_types/*.lcm
mkdir -p "$tmp/classes" "$(dirname "$out")"
javac -cp "$lcm_jar" -d "$tmp/classes" "$tmp"/src/dsm/*.java 2>"$tmp/javac.log" \
  || { cat "$tmp/javac.log" >&2; exit 1; }
jar cf "$tmp/out.jar" -C "$tmp/classes" .
mv -f "$tmp/out.jar" "$out"
echo "$out"
