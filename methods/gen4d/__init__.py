"""The 4D-generation baselines of the `gen4d` suite: world models trained on the same corpus and split as
PointAction, each a stand-in for a family of published systems whose weights cannot be had here
(docs/gen4d.md). `persistence` (frame 0 repeated) is the floor every 4D table shows."""
