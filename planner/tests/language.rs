//! The seed's key-phrase step: the four commands of the grammar, variants, and refusals.

use lbrgrasp_planner::language::{parse, Command, LanguageError};

fn grasp(object: &str, place: Option<&str>) -> Command {
    Command::Grasp {
        object: object.into(),
        place: place.map(Into::into),
    }
}

#[test]
fn issue_commands() {
    assert_eq!(
        parse("Please grasp the orange drill"),
        Ok(grasp("orange drill", None))
    );
    assert_eq!(parse("grasp the plier"), Ok(grasp("plier", None)));
    assert_eq!(
        parse("pick up the black tool"),
        Ok(grasp("black tool", None))
    );
    assert_eq!(
        parse("Grasp the blue block and put it in the box"),
        Ok(grasp("blue block", Some("box")))
    );
}

#[test]
fn variants_normalise() {
    assert_eq!(
        parse("  GRAB a Green-Block, please. "),
        Ok(grasp("green-block", None))
    );
    assert_eq!(parse("Please, take the cup!"), Ok(grasp("cup", None)));
    assert_eq!(
        parse("grasp the cup and put it in the box please please"),
        Ok(grasp("cup", Some("box")))
    );
    assert_eq!(parse("pick the drill"), Ok(grasp("drill", None)));
    assert_eq!(
        parse("grasp the orange block and place it on the red tray"),
        Ok(grasp("orange block", Some("red tray")))
    );
    assert_eq!(
        parse("get the screwdriver and drop it into box"),
        Ok(grasp("screwdriver", Some("box")))
    );
    assert_eq!(parse("stop"), Ok(Command::Stop));
    assert_eq!(parse("Please cancel."), Ok(Command::Stop));
}

#[test]
fn refusals_never_guess() {
    assert_eq!(parse(""), Err(LanguageError::Empty));
    assert_eq!(parse(" ,. "), Err(LanguageError::Empty));
    assert!(matches!(
        parse("hello robot"),
        Err(LanguageError::UnknownGrammar(_))
    ));
    assert!(matches!(
        parse("orange drill"),
        Err(LanguageError::UnknownGrammar(_))
    ));
    assert!(matches!(
        parse("please"),
        Err(LanguageError::UnknownGrammar(_))
    ));
    assert!(matches!(
        parse("do not grasp the drill"),
        Err(LanguageError::UnknownGrammar(_))
    ));
    assert_eq!(parse("grasp"), Err(LanguageError::MissingObject));
    assert_eq!(parse("grasp the"), Err(LanguageError::MissingObject));
    assert!(matches!(
        parse("grasp the drill and the plier"),
        Err(LanguageError::BadPlace(_))
    ));
    assert!(matches!(
        parse("grasp the drill and put it"),
        Err(LanguageError::BadPlace(_))
    ));
    assert!(matches!(
        parse("grasp the drill and put it in"),
        Err(LanguageError::BadPlace(_))
    ));
    assert!(matches!(
        parse("grasp the drill and"),
        Err(LanguageError::BadPlace(_))
    ));
    assert!(matches!(
        parse("grasp the very big heavy old rusty drill"),
        Err(LanguageError::PhraseTooLong(_))
    ));
    assert!(matches!(
        parse("grasp the dr/ill"),
        Err(LanguageError::BadWord(_))
    ));
    assert!(matches!(
        parse("stop the drill"),
        Err(LanguageError::UnknownGrammar(_))
    ));
}

#[test]
fn error_texts_explain_the_grammar() {
    let e = parse("make coffee").unwrap_err().to_string();
    assert!(
        e.contains("make coffee") && e.contains("grasp the <object>"),
        "{e}"
    );
    let e = parse("grasp").unwrap_err().to_string();
    assert!(e.contains("which object"), "{e}");
}
