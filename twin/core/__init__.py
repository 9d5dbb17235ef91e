"""The ground floor, which knows nothing of the arm: rotations and directions on the sphere (``rotations``), the
error classes (``errors``), where the assets and the user's own files live (``assets``), text files read strictly
(``textfiles``), output folders written as a unit and atomic files (``io``), ordered worker pools (``parallel``),
imports on first use (``lazy``), modules and names kept at their old paths for a release (``moved``),
progress bars of the long commands (``progress``) and the build of the optional C parts (``native``). It imports nothing of
magtwin's; every other wing may import it."""
