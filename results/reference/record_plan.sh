# The decisive record's plan as its scripts need it (PLAN.md 2026-12-17), sourced by disrupt_victims.sh and
# record_final.sh from the repository root, so both agree on which victims still need a disruption part.
planned=184  # members of the zoo's plan: 60 first, 84 zoo seeds 3-9, 40 sensitivity
planned_zoo=120  # of which purpose zoo: 4 scenarios x 3 algorithms x seeds 0-9
listed() { echo $(( $(wc -l < agents/zoo/manifest.csv) - 1 )); }
listed_zoo() { tail -n +2 agents/zoo/manifest.csv | awk -F, '$7 == "zoo"' | wc -l; }
pending() {  # manifest paths (column 8) of new victims without a part: purpose (7) zoo with seed (3) >= 3
  tail -n +2 agents/zoo/manifest.csv | awk -F, '($7 == "zoo" && $3 >= 3) || $7 == "alpha-sensitivity" {print $8}' |
    while read -r path; do [ -f "results/reference/disruption/$path/final.csv" ] || echo "$path"; done
}
