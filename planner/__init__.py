"""The rule-based text planner: sentence -> lexicon signs, fingerspelled letters and generated
phrases, joined into one signing (planner, lexicon, joins). bpy-free; it sits above model/."""
