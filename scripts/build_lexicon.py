"""Build a lexicon folder from recordings named by word (videos, .pose or landmark JSON).

    .venv/bin/python scripts/build_lexicon.py SOURCE --sign-language ase --out DIR
        [--spoken-language en] [--no-holistic]

SOURCE is a folder of recordings named by their word (`thank_you.json` = "thank you") or a
CSV of word,file. DIR gets index.csv + one .pose per sign (the planner's lexicon format,
docs/lexicon.md), single letters in DIR/letters (an alphabet folder), report.json, and for
videos the MediaPipe Holistic landmarks in DIR/holistic. Use the folders with the batch
(`--lexicon DIR --lexicon DIR/letters`) or the add-on preferences (Extra Lexicon Folders).
Per word it prints the frames kept and the share of frames with both hands tracked; the last
line is a JSON summary. Exit 0 when every recording was used, 1 when some failed, 2 when none.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

from signgen.planner.lexicon_build import LexiconBuildError, build_lexicon  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("source", help="folder of recordings named by word, or a word,file CSV")
    p.add_argument("--sign-language", required=True, help="ISO 639-3 code, e.g. ase")
    p.add_argument("--spoken-language", default="en", help="the words' language (default en)")
    p.add_argument("--out", required=True, help="output lexicon folder")
    p.add_argument("--no-holistic", action="store_true",
                   help="do not keep the Holistic .pose of video sources")
    args = p.parse_args(argv)
    try:
        summary = build_lexicon(args.source, args.out, args.sign_language,
                                spoken_language=args.spoken_language,
                                keep_holistic=not args.no_holistic,
                                log=lambda line: print(line, flush=True))
    except LexiconBuildError as exc:
        print(f"build_lexicon: {exc}", file=sys.stderr)
        return 2
    print("use it: batch " + " ".join(f"--lexicon {f}" for f in summary["folders"])
          + "; add-on preferences, Extra Lexicon Folders: " + ";".join(summary["folders"]))
    short = {k: v for k, v in summary.items() if k != "per_word"}
    short["both_hands"] = {r["word"]: r["both_hands"] for r in summary["per_word"]
                           if r["status"] == "ok"}
    print(json.dumps(short, ensure_ascii=False))
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
