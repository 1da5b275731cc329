# LabPics V2 vessel types -> the LabGlass-IS category names.
# Use with: labglass convert LABPICS/ dataset.json --from labpics --to coco --label-map THIS_FILE
#
# The reader labels each vessel with its most specific type (labglass_is/io/labpics.py:
# "RoundFlask" for ["Vessel", "RoundFlask", "Flask"]). Types with no LabGlass-IS category
# become class-agnostic ignore regions (__ignore__), not background: they are real vessels that
# a model may rightly segment, so neither training nor scoring should count them against it.
# The conversion report counts them with the ignore regions. A type in neither list stops the
# conversion with its count (or is dropped and counted with --drop-unknown). Spellings follow
# the LabPics class list ("Pippete", "Burete").
map:
  Beaker: beaker
  RoundFlask: round_bottom_flask
  Erlenmeyer: conical_flask
  Cylinder: graduated_cylinder
  Tube: test_tube
  SeparatoryFunnel: separatory_funnel
  Funnel: funnel
  Condenser: condenser
  Jar: jar
  # LabPics' dishes are shallow open glass dishes (Petri, crystallising, evaporating)
  Dish: evaporating_dish
  # glass (Pasteur) pipettes, as in common_synonyms.yaml
  Pippete: dropper
  Pipette: dropper
  # no LabGlass-IS category
  Flask: __ignore__
  Vessel: __ignore__
  Vial: __ignore__
  Bottle: __ignore__
  Bowl: __ignore__
  Syringe: __ignore__
  Burete: __ignore__
  Burette: __ignore__
  ChromatographyColumn: __ignore__
  Connector: __ignore__
  HeatingVessel: __ignore__
